"""
The controller's check of one measured joint_states message, read from its bytes.

A message is good when it holds the base's joints (others may be extra), with finite
values and every steer angle within its joint range (with ``common.STEER_RANGE_MARGIN``);
else it is dropped with the reason. One that holds none of the base's joints is not for
the controller (an arm, a torso) and is neither.
"""

from typing import Optional

from . import cdr, common


class JointStatesCheck:
    """Read and judge joint_states bytes for the base's joints."""

    def __init__(self, joints, n: int):
        self.n = n
        self.reader = cdr.JointStateReader(joints, common.JointStateError)
        self._bounds = (None, ())     # (geometry, per wheel (lowest, highest) angle)

    def steer_out_of_range(self, steer, g) -> Optional[str]:
        """Say what is wrong if a steer angle is outside its range in geometry ``g``."""
        if self._bounds[0] is not g:
            m = common.STEER_RANGE_MARGIN
            self._bounds = g, tuple(zip((g.steer_lower - m).tolist(),
                                        (g.steer_upper + m).tolist()))
        for i, (s, (lo, hi)) in enumerate(zip(steer, self._bounds[1])):
            if not (lo <= s <= hi):
                return (f'steer angle {s:.6g} rad of wheel {i} outside its joint range '
                        f'[{float(g.steer_lower[i]):.6g}, {float(g.steer_upper[i]):.6g}]')
        return None

    def judge(self, item: list, g) -> bool:
        """
        Read and check one taken joint_states [bytes, received_ns, None] in place.

        Its third entry becomes the ``JointSample`` (good), the error (dropped: malformed
        bytes, non-finite values, a steer angle out of range in geometry ``g``) or False
        (none of the base's joints); return whether it is good.
        """
        try:
            js = self.reader.read(item[0])   # None: none of the base's joints (ros/cdr.py)
        except (common.JointStateError, cdr.CdrError) as e:
            item[2] = e
            return False
        if js is None:
            item[2] = False
            return False
        if not (cdr.all_finite(js.position) and cdr.all_finite(js.velocity)):
            item[2] = common.JointStateError('non-finite values')
            return False
        problem = self.steer_out_of_range(js.position[:self.n], g)
        if problem:
            item[2] = common.JointStateError(problem)
            return False
        item[2] = js
        return True
