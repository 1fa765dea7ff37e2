"""The canonical body segments and their T-pose (DESIGN.md, "Canonical pose representation").

World and T-pose frame: +Y up, the body faces +Z, so +X is the body's left. At the T-pose every
segment's frame is aligned with the world; a segment's orientation is then the rotation from that
rest frame to its frame now.
"""

SEGMENTS = (
    "pelvis", "sternum", "head",
    "l_shoulder", "r_shoulder", "l_upper_arm", "r_upper_arm", "l_forearm", "r_forearm",
    "l_thigh", "r_thigh", "l_shank", "r_shank",
)  # fmt: skip

# The body's kinematic tree over the segments (child -> parent); pelvis is the root.
SEGMENT_PARENT = {
    "sternum": "pelvis", "head": "sternum",
    "l_shoulder": "sternum", "r_shoulder": "sternum",
    "l_upper_arm": "l_shoulder", "r_upper_arm": "r_shoulder",
    "l_forearm": "l_upper_arm", "r_forearm": "r_upper_arm",
    "l_thigh": "pelvis", "r_thigh": "pelvis", "l_shank": "l_thigh", "r_shank": "r_thigh",
}  # fmt: skip

# Direction of each segment's bone (proximal to distal joint; upward along the trunk) at the T-pose.
TPOSE_BONE_DIRECTION = {
    "pelvis": (0, 1, 0), "sternum": (0, 1, 0), "head": (0, 1, 0),
    "l_shoulder": (1, 0, 0), "r_shoulder": (-1, 0, 0),
    "l_upper_arm": (1, 0, 0), "r_upper_arm": (-1, 0, 0),
    "l_forearm": (1, 0, 0), "r_forearm": (-1, 0, 0),
    "l_thigh": (0, -1, 0), "r_thigh": (0, -1, 0), "l_shank": (0, -1, 0), "r_shank": (0, -1, 0),
}  # fmt: skip
