"""``kneestream rig suggest``: a rig mapping draft for a BVH skeleton no built-in rig knows."""

import argparse
import sys
from pathlib import Path

from imu_pose.bvh_reader import read_bvh
from imu_pose.rig import load_rig
from imu_pose.rig_suggest import suggest_rig


def run_suggest(args: argparse.Namespace) -> int:
    draft = load_rig(args.rig) if args.rig else None
    name = args.name or (draft.name if draft else args.files[0].name.split(".")[0])
    suggestion = suggest_rig([read_bvh(path) for path in args.files], name, draft)
    source = ", ".join(path.name for path in args.files[:3]) + (" ..." if len(args.files) > 3 else "")
    text = suggestion.as_toml(source)
    if args.out:
        args.out.write_text(text, encoding="utf-8")
        print(f"kneestream: wrote {args.out}; check it with kneestream inspect FILE --format bvh --rig {args.out}",
              file=sys.stderr)  # fmt: skip
    else:
        print(text, end="")
    return 0


def add_rig_commands(commands: argparse._SubParsersAction) -> None:
    rig = commands.add_parser("rig", help="tools for a new skeleton's rig mapping")
    tools = rig.add_subparsers(dest="rig_command", required=True, parser_class=type(rig))
    suggest = tools.add_parser(
        "suggest", help="a mapping draft (TOML) from upright walking frames of BVH files of one rig"
    )
    suggest.add_argument("files", nargs="+", type=Path, help="walks of one rig; several people give a better draft")
    suggest.add_argument("--rig", help="a draft mapping whose unit, up axis, lead-in and joints are kept")
    suggest.add_argument("--name", help="the draft's rig name (default: the draft's, or the first file's)")
    suggest.add_argument("--out", type=Path, help="write the draft here instead of printing it")
    suggest.set_defaults(run=run_suggest)
