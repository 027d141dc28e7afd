"""
The controller's odometry output: ``odom`` and the odom -> base_link transform on ``/tf``.

Both are published serialized (``ros/cdr.py``), stamped with the joint states the pose comes
from; the frame ids are encoded once (again when a parameter changes them), the pose
covariance when its diagonal changes. The twist covariance grows with the rigid-fit
residual of the measured wheels (wheels that disagree make the twist less certain).
"""

from nav_msgs.msg import Odometry as OdometryMsg

from . import cdr, common

try:
    from tf2_msgs.msg import TFMessage
except ImportError:         # not on PyPI: the venv may lack it; the node runs without TF
    TFMessage = None


class OdomOutput:
    """The ``odom`` and ``/tf`` publishers of a node, and their encoders."""

    def __init__(self, node, depth: int, publish_tf: bool):
        self.odom_pub = node.create_publisher(OdometryMsg, 'odom', depth)
        self._odom_encoder = cdr.OdometryEncoder('', '')
        self._pose_cov = ((), [])               # (diagonal, covariance) last encoded
        self.tf_pub = None
        if TFMessage is not None:
            self.tf_pub = node.create_publisher(TFMessage, '/tf', depth)
            self._tf_encoder = cdr.TransformEncoder('', '')
        elif publish_tf:
            node.get_logger().warning('tf2_msgs cannot be imported: running without TF '
                                      '(no odom -> base_link on /tf)')

    def publish(self, od, stamp, own: dict, d_max: float) -> None:
        """
        Publish the pose and twist of ``od`` (an ``Odometry``) stamped ``stamp`` (sec, ns).

        ``own``: the node's parameters (frames, covariances, what to publish); ``d_max``
        [m]: the geometry's largest axis distance (the residual's share of the yaw rate).
        """
        frame, child = own['odom_frame'], own['base_frame']
        x, y, yaw = od.pose.tolist()
        q = common.quaternion_from_yaw(yaw)
        if own['publish_odom']:
            p = own['pose_covariance_diagonal']
            if self._pose_cov[0] != p:
                self._pose_cov = list(p), common.diagonal_covariance(p)
            t = list(own['twist_covariance_diagonal'])
            r2 = od.residual * od.residual
            t[0] += r2
            t[1] += r2
            t[5] += r2 / d_max ** 2
            enc = self._odom_encoder
            if (enc.frame_id, enc.child_frame_id) != (frame, child):
                enc = self._odom_encoder = cdr.OdometryEncoder(frame, child)
            self.odom_pub.publish(enc.encode(*stamp, x, y, q, [float(v) for v in od.twist],
                                             self._pose_cov[1],
                                             common.diagonal_covariance(t)))
        if self.tf_pub is not None and own['publish_tf']:
            enc = self._tf_encoder
            if (enc.frame_id, enc.child_frame_id) != (frame, child):
                enc = self._tf_encoder = cdr.TransformEncoder(frame, child)
            self.tf_pub.publish(enc.encode(*stamp, x, y, q))
