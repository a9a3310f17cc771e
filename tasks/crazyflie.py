"""A visual-only Crazyflie 2.1 built from primitives (no collision shapes, no dynamics).

Dimensions follow Bitcraze's datasheet (92 x 92 x 29 mm, 27 g) and the cf2x URDF used by
GLEAM/GenNBV (rotors at +-28 mm, rotor radius 23 mm). The task teleports it; it only has to look
right in videos, so it is hidden from the depth cameras (which sit at its centre).
"""

from __future__ import annotations

import numpy as np
import sapien
from transforms3d.euler import euler2quat

from mani_skill.utils.structs import Actor

FRAME_COLOR = (0.12, 0.12, 0.14)
BOARD_COLOR = (0.05, 0.35, 0.15)
MOTOR_COLOR = (0.6, 0.6, 0.62)
PROPELLER_COLOR = (0.9, 0.9, 0.92)
ROTOR_OFFSET_M = 0.028
PROPELLER_RADIUS_M = 0.0231


def build_crazyflie(scene, name: str = "crazyflie", scale: float = 1.0, initial_z: float = 1.5) -> Actor:
    """Build the drone as a kinematic, visual-only actor in every sub-scene.

    ``scale`` > 1 enlarges it for bird's-eye videos of large houses (a 9 cm drone is a few pixels).
    """
    builder = scene.create_actor_builder()
    s = float(scale)

    def box(centre, half, color, yaw=0.0):
        pose = sapien.Pose(p=np.asarray(centre) * s, q=euler2quat(0, 0, yaw))
        builder.add_box_visual(pose=pose, half_size=np.asarray(half) * s, material=color)

    def disc(centre, radius, half_height, color):
        # SAPIEN cylinders run along x; pitch them so they stand along z.
        pose = sapien.Pose(p=np.asarray(centre) * s, q=euler2quat(0, -np.pi / 2, 0))
        builder.add_cylinder_visual(pose=pose, radius=radius * s, half_length=half_height * s, material=color)

    box((0, 0, 0), (0.016, 0.016, 0.0008), BOARD_COLOR)                    # main PCB
    box((0, 0, -0.006), (0.010, 0.015, 0.004), FRAME_COLOR)                 # battery under the board
    for k, (sx, sy) in enumerate([(1, 1), (-1, 1), (-1, -1), (1, -1)]):
        yaw = np.arctan2(sy, sx)
        mid = np.array([sx, sy]) * ROTOR_OFFSET_M / 2
        box((mid[0], mid[1], 0.0), (0.0205, 0.0032, 0.0018), FRAME_COLOR, yaw)  # arm
        rotor = (sx * ROTOR_OFFSET_M, sy * ROTOR_OFFSET_M)
        disc((rotor[0], rotor[1], 0.004), 0.0035, 0.0075, MOTOR_COLOR)            # motor
        disc((rotor[0], rotor[1], 0.0125), PROPELLER_RADIUS_M, 0.0006, PROPELLER_COLOR)  # propeller
        box((rotor[0], rotor[1], -0.006), (0.0015, 0.0015, 0.0045), FRAME_COLOR)  # leg
    builder.initial_pose = sapien.Pose(p=[0, 0, initial_z])
    return builder.build_kinematic(name=name)
