"""The plant models a closed loop can run on, built by name."""

from .mujoco.plant import PLANT_MODELS
from .plant import Plant

__all__ = ['make_plant', 'PLANT_MODELS']


def make_plant(plant_model: str, geometry, limits, **kwargs):
    """
    Build the plant ``plant_model`` (``kinematic`` or ``mujoco``) with ``kwargs``.

    Raises ValueError for an unknown model and ``MujocoUnavailable`` (a RuntimeError with
    what to install) when the physics plant is asked for without the ``mujoco`` package.
    """
    if plant_model == 'kinematic':
        return Plant(geometry, limits, **kwargs)
    if plant_model == 'mujoco':
        from .mujoco import MujocoPlant
        return MujocoPlant(geometry, limits, **kwargs)
    raise ValueError(f'unknown plant model {plant_model!r}: use ' + ' or '.join(PLANT_MODELS))
