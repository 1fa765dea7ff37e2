"""The mirror augmentation is the body reflected: a Human3.6M file mirrored row by row reads, through
forward kinematics and the rig, as the mirrored tokens of every preset.

Exactly so for every joint but those of the segments whose rig posture ``turn`` was measured
(Human3.6M's head and clavicles, ``imu_pose/rigs/h36m.toml``): those turns are not mirror images
of each other, so a mirrored file reads as the mirrored body with the unmirrored turns."""

import numpy as np
import pytest

from aepm.mirror import mirror_permutation, mirror_windows, swap_sides, token_names
from aepm.windows import track_from_file
from imu_pose.expmap_skeletons import H36M_SKELETON
from imu_pose.recording import load_recording
from imu_pose.rig import load_rig


def _mirrored_h36m_file(raw: np.ndarray, path) -> None:
    """Rows swapped left for right; rotations (x, -y, -z), the root's body-frame step (-x, y, z)."""
    names = H36M_SKELETON.names
    mirrored = raw[:, [0, *(1 + names.index(swap_sides(n)) for n in names)]] * np.array([1.0, -1.0, -1.0])
    mirrored[:, 0] = raw[:, 0] * np.array([-1.0, 1.0, 1.0])
    np.savetxt(path, mirrored.reshape(len(raw), -1), delimiter=",", fmt="%.9f")


@pytest.mark.parametrize("preset", ["paper", "full", "sparse8", "legs4"])
def test_a_mirrored_recording_reads_as_mirrored_tokens(data_root, tmp_path, preset):
    recording = load_recording(data_root / "h36m/S1/walking_1.txt.xz", "h36m")
    path = tmp_path / "walking_1.txt"
    _mirrored_h36m_file(recording.motion.raw_expmap[:300], path)
    original = track_from_file(data_root / "h36m/S1/walking_1.txt.xz", preset, "h36m").tokens[:300]
    mirrored = track_from_file(path, preset, "h36m").tokens
    turned = {s for s, mapping in load_rig("h36m").segments.items() if mapping.turn_deg}
    exact = [i for i, name in enumerate(token_names(preset)) if not turned & set(name.split("<-"))]
    assert len(exact) >= 5
    np.testing.assert_allclose(mirror_windows(original, preset)[:, exact], mirrored[:, exact], atol=2e-4)
    assert not np.allclose(original[:, exact], mirrored[:, exact], atol=1e-2)


def test_the_mirror_swaps_the_knees_and_undoes_itself():
    for preset in ("paper", "full", "sparse8", "legs4"):
        permutation = mirror_permutation(preset)
        assert np.array_equal(permutation[permutation], np.arange(len(permutation)))
    windows = np.random.default_rng(0).normal(size=(2, 25, 13, 3)).astype(np.float32)
    np.testing.assert_array_equal(mirror_windows(mirror_windows(windows, "full"), "full"), windows)
    assert mirror_permutation("full")[-1] == 11  # the right knee's mirror is the left knee
