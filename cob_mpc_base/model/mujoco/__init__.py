"""
A physics plant: the wheel modules and the base simulated by MuJoCo.

``mjcf.build_mjcf`` writes the model from the configured geometry; ``MujocoPlant`` has the
interface of the kinematic ``Plant`` (``command``, ``command_lists``, ``advance``,
``sample``, ``state``) and records what the wheels do to the floor (slip, contact forces,
scrubbing energy). Importing this package does not import ``mujoco``; building a plant does.
"""

from .mjcf import build_mjcf, PhysicsParams
from .plant import MujocoPlant, MujocoUnavailable, PLANT_MODELS, require_mujoco

__all__ = ['build_mjcf', 'MujocoPlant', 'MujocoUnavailable', 'PhysicsParams', 'PLANT_MODELS',
           'require_mujoco']
