"""The UR5 model: ``UR5()`` (embedded URDF) or ``UR5.from_urdf(path)``; ``fk``, ``link_poses``,
``collision_shapes``, ``clearances``, ``ik``, ``ik_nearest``, ``move_time``, ``pick_time``,
``push_time``. Arrays are float64."""

from forearm_push._core import UR5

__all__ = ["UR5"]
