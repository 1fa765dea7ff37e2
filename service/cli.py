"""The ``kneestream`` command line.

Every command fails with one line on standard error (``kneestream: error: ...``) and exit code 2
on a bad file or flag, never with a traceback.
"""

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from imu_pose.datasets import describe
from imu_pose.errors import MotionFileError
from imu_pose.inspection import summarise
from imu_pose.recording import FORMATS, load_recording
from service.demo import run_demo


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, as every other failure
        self.exit(2, f"kneestream: error: {message} (see kneestream {self.prog.split()[-1]} --help)\n")


def _inspect(args: argparse.Namespace) -> int:
    known = describe(args.file)
    rate_hz = known.rate_hz if known else None
    recording = load_recording(args.file, args.format, args.rig, rate_hz=rate_hz)
    summary = summarise(recording)
    if args.json:
        print(json.dumps(summary.as_dict(), indent=2))
    else:
        print(summary.as_text())
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="kneestream", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    inspect = commands.add_parser(
        "inspect", help="what a recording holds: rate, frames, segments, knee range"
    )
    inspect.add_argument("file", type=Path)
    inspect.add_argument("--format", required=True, choices=FORMATS)
    inspect.add_argument("--rig", help="BVH rig: a built-in name (cmu_bvh, bandai1) or a mapping file")
    inspect.add_argument("--json", action="store_true", help="print the summary as JSON")
    inspect.set_defaults(run=_inspect)

    demo = commands.add_parser("demo", help="show what kneestream does on the shared recordings")
    demo.add_argument("--data", type=Path, help="the shared data folder (default: ../shared/data)")
    demo.add_argument("--out", type=Path, default=Path("demo-output"), help="where the figure goes")
    demo.set_defaults(run=lambda a: run_demo(a.data, a.out))
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except (MotionFileError, ValueError, KeyError, OSError) as error:
        message = error.args[0] if isinstance(error, KeyError) and error.args else error
        print(f"kneestream: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
