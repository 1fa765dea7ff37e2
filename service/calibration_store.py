"""Each device's sensor calibration kept on disk, so that a restarted daemon resumes at once.

The mountings do not change when the software restarts, and with magnetometers the filters'
heading is absolute, so the wearer's facing holds too: a daemon started mid-walk resumes on the
kept calibration instead of waiting for a new protocol (which a person walking never does). A
calibration older than ``max_age_s`` (the sensors may have been taken off and put on again), of
another sensor preset, or unreadable, is not used. Files are JSON, written atomically; nothing in
them is executed.
"""

import json
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path

from imu_pose.calibration import Calibration

log = logging.getLogger("kneestream.serve")


@dataclass(frozen=True)
class CalibrationStore:
    folder: Path
    sensors: str  # the preset the calibrations are of
    max_age_s: float

    def _path(self, device: str) -> Path:
        return self.folder / f"{device}.calibration.json"

    def save(self, device: str, calibration: Calibration) -> None:
        record = {"v": 1, "device": device, "sensors": self.sensors, "saved_unix_s": time.time(),
                  **calibration.as_dict()}  # fmt: skip
        self.folder.mkdir(parents=True, exist_ok=True)
        partial = self._path(device).with_suffix(".partial")
        partial.write_text(json.dumps(record))
        os.replace(partial, self._path(device))

    def load(self, device: str) -> Calibration | None:
        """The device's kept calibration, or None (why is logged)."""
        path = self._path(device)
        if not path.is_file():
            return None
        try:
            record = json.loads(path.read_text())
            age_s = time.time() - float(record["saved_unix_s"])
            if record.get("sensors") != self.sensors:
                raise ValueError(f"of preset {record.get('sensors')!r}, not {self.sensors!r}")
            calibration = Calibration.from_dict(record)
        except (OSError, ValueError, KeyError, TypeError) as error:
            log.warning(json.dumps({"event": "calibration_not_resumed", "device": device, "why": str(error)[:200]}))
            return None
        if not 0.0 <= age_s <= self.max_age_s:
            why = f"{age_s:.0f} s old, over {self.max_age_s:.0f} s"
            log.warning(json.dumps({"event": "calibration_not_resumed", "device": device, "why": why}))
            return None
        return calibration
