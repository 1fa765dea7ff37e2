"""The fixed skeletons behind the exp-map text formats.

These are published data, not code: the 32-joint Human3.6M exp-map skeleton (bone offsets in mm,
as released with Martinez et al. 2017, "On human motion prediction using recurrent neural
networks") and the 38-joint CMU exp-map skeleton (offsets in CMU ASF length units, as released
with Li et al. 2018, "Convolutional sequence to sequence model for human dynamics").
Joint ``j`` sits at its parent plus ``offset[j]``; its rotation turns the bones to its children.
"""

import numpy as np

from imu_pose.skeleton import Skeleton

H36M_JOINTS = (
    "hips", "r_hip", "r_knee", "r_ankle", "r_toe", "r_toe_end",
    "l_hip", "l_knee", "l_ankle", "l_toe", "l_toe_end",
    "spine", "spine1", "neck", "head", "head_end",
    "l_shoulder", "l_arm", "l_forearm", "l_hand", "l_thumb", "l_thumb_end", "l_wrist_end", "l_wrist_end_site",
    "r_shoulder", "r_arm", "r_forearm", "r_hand", "r_thumb", "r_thumb_end", "r_wrist_end", "r_wrist_end_site",
)  # fmt: skip
H36M_PARENTS = (
    -1, 0, 1, 2, 3, 4, 0, 6, 7, 8, 9, 0, 11, 12, 13, 14, 12, 16, 17, 18, 19, 20, 19, 22,
    12, 24, 25, 26, 27, 28, 27, 30,
)  # fmt: skip
_H36M_OFFSETS_MM = np.array([
    [0, 0, 0], [-132.948591, 0, 0], [0, -442.894612, 0], [0, -454.206447, 0],
    [0, 0, 162.767078], [0, 0, 74.999437], [132.948826, 0, 0], [0, -442.894413, 0],
    [0, -454.206590, 0], [0, 0, 162.767426], [0, 0, 74.999948], [0, 0.1, 0],
    [0, 233.383263, 0], [0, 257.077681, 0], [0, 121.134938, 0], [0, 115.002227, 0],
    [0, 257.077681, 0], [0, 151.034226, 0], [0, 278.882773, 0], [0, 251.733451, 0],
    [0, 0, 0], [0, 0, 99.999627], [0, 100.000188, 0], [0, 0, 0],
    [0, 257.077681, 0], [0, 151.031437, 0], [0, 278.892924, 0], [0, 251.728680, 0],
    [0, 0, 0], [0, 0, 99.999888], [0, 137.499922, 0], [0, 0, 0],
])  # fmt: skip

H36M_SKELETON = Skeleton(H36M_JOINTS, H36M_PARENTS, _H36M_OFFSETS_MM * 1e-3)

CMU_EXPMAP_JOINTS = (
    "hips", "l_hip_root", "l_hip", "l_knee", "l_ankle", "l_toe", "l_toe_end",
    "r_hip_root", "r_hip", "r_knee", "r_ankle", "r_toe", "r_toe_end",
    "spine_root", "lower_back", "upper_back", "thorax", "lower_neck", "upper_neck", "head",
    "l_clavicle", "l_shoulder", "l_elbow", "l_wrist", "l_hand", "l_fingers", "l_fingers_end",
    "l_thumb", "l_thumb_end",
    "r_clavicle", "r_shoulder", "r_elbow", "r_wrist", "r_hand", "r_fingers", "r_fingers_end",
    "r_thumb", "r_thumb_end",
)  # fmt: skip
CMU_EXPMAP_PARENTS = (
    -1, 0, 1, 2, 3, 4, 5, 0, 7, 8, 9, 10, 11, 0, 13, 14, 15, 16, 17, 18, 15, 20, 21, 22, 23, 24, 25,
    23, 27, 15, 29, 30, 31, 32, 33, 34, 32, 36,
)  # fmt: skip
_CMU_OFFSETS_UNITS = np.array([
    [0, 0, 0], [0, 0, 0], [1.65674, -1.80282, 0.62477], [2.5972, -7.13576, 0],
    [2.49236, -6.8477, 0], [0.19704, -0.54136, 2.14581], [0, 0, 1.11249], [0, 0, 0],
    [-1.6107, -1.80282, 0.62476], [-2.59502, -7.12977, 0], [-2.4678, -6.78024, 0],
    [-0.23024, -0.63258, 2.13368], [0, 0, 1.11569], [0, 0, 0], [0.01961, 2.0545, -0.14112],
    [0.01021, 2.06436, -0.05921], [0, 0, 0], [0.00713, 1.56711, 0.14968],
    [0.03429, 1.56041, -0.10006], [0.01305, 1.6256, -0.05265], [0, 0, 0],
    [3.54205, 0.90436, -0.17364], [4.86513, 0, 0], [3.35554, 0, 0], [0, 0, 0], [0.66117, 0, 0],
    [0.53306, 0, 0], [0, 0, 0], [0.5412, 0, 0.5412], [0, 0, 0], [-3.49802, 0.75994, -0.32616],
    [-5.02649, 0, 0], [-3.36431, 0, 0], [0, 0, 0], [-0.73041, 0, 0], [-0.58887, 0, 0], [0, 0, 0],
    [-0.59786, 0, 0.59786],
])  # fmt: skip
# One CMU ASF length unit: the ASF files declare "length 0.45", i.e. 1/0.45 inch.
CMU_UNIT_M = 0.0254 / 0.45

CMU_EXPMAP_SKELETON = Skeleton(CMU_EXPMAP_JOINTS, CMU_EXPMAP_PARENTS, _CMU_OFFSETS_UNITS * CMU_UNIT_M)
