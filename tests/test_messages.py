"""The wire format: good IMU batches parse, bad ones are rejected with a one-line reason."""

import json

import pytest

from service.messages import KneeEstimate, parse_imu_batch


def _batch(**changes) -> bytes:
    message = {"v": 1, "t": [0.00, 0.01], "gyr": [[0, 0, 0.1], [0, 0, 0.2]], "acc": [[0, 0, 9.8]] * 2,
               "mag": [[20, 0, -40]] * 2}  # fmt: skip
    message.update(changes)
    return json.dumps(message).encode()


def test_a_good_batch_parses_with_or_without_a_magnetometer():
    batch = parse_imu_batch(_batch())
    assert batch.t == [0.0, 0.01] and batch.gyr[1] == (0.0, 0.0, 0.2)
    assert parse_imu_batch(_batch(mag=None)).mag is None
    assert parse_imu_batch(_batch(extra="ignored")).v == 1


@pytest.mark.parametrize(
    ("payload", "kind", "reason"),
    [
        (b"{not json", "not_json", "not_json"),
        (_batch(v=2), "invalid", "v"),
        (_batch(t=[0.01, 0.01]), "time_not_increasing", "increase strictly"),
        (_batch(t=[0.0, float("nan")]), "not_finite", "finite"),
        (_batch(gyr=[[0, 0, 0]]), "invalid", "one row per time stamp"),
        (_batch(acc=[[0, 0, 9.8], [0, 0, float("inf")]]), "not_finite", "finite"),
        (_batch(gyr=[[0, 0, 50.0], [0, 0, 0]]), "implausible", "2000 deg/s"),
        (_batch(acc=[[0, 0, 400.0], [0, 0, 9.8]]), "implausible", "16 g"),
        (_batch(t=[], gyr=[], acc=[], mag=[]), "too_many_samples", "1 to 1000 samples"),
        (_batch(gyr=[[0, 0], [0, 0]]), "invalid", "gyr"),
        (_batch(t="soon"), "invalid", "t"),
        # strict, as the wire format says: numbers are JSON numbers, v the integer 1
        (_batch(t=["12.3", "12.31"]), "invalid", "t.0"),
        (_batch(gyr=[[True, 0, 0], [0, 0, 0]]), "invalid", "gyr.0.0"),
        (_batch(acc=[["9.8", 0, 0], [0, 0, 9.8]]), "invalid", "acc.0.0"),
        (_batch(v=True), "invalid", "v"),
        (_batch(v=1.0), "invalid", "v"),
    ],
)
def test_a_bad_batch_is_rejected_with_a_one_line_reason(payload, kind, reason):
    with pytest.raises(ValueError, match=reason) as error:
        parse_imu_batch(payload)
    assert "\n" not in str(error.value) and str(error.value).startswith(f"{kind}: ")


def test_an_estimate_serialises_to_the_design_fields():
    estimate = KneeEstimate(t=1.5, angle_deg=20.0, var_deg2=4.0, aepm={"mean_deg": 21.0, "var_deg2": 5.0},
                            thigh=None, status="ok", latency_ms=3.2)  # fmt: skip
    assert json.loads(estimate.model_dump_json()) == {
        "v": 1, "t": 1.5, "angle_deg": 20.0, "var_deg2": 4.0, "aepm": {"mean_deg": 21.0, "var_deg2": 5.0},
        "thigh": None, "status": "ok", "latency_ms": 3.2,
    }  # fmt: skip
