"""`t2fpv-bench render`: what one ego pedestrian sees at one frame, as a PNG.

Left: the instance segmentation of the other pedestrians (one colour each) with the 2D boxes of
the simulated detections (false positives in red).  Right: a top-down view around the ego
(heading up) with the field-of-view cone, the GT positions of everyone present, the detections
(crosses) and the tracks of the window whose last observed frame is this frame (when the ego is
present in all its 8 frames), tracked with the Kalman noise the dataset uses for that file: the
noise estimated from the train split of the file's fold.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from t2fpv_bench.commands import add_raw_argument
from t2fpv_bench.errors import BenchError


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``render``."""
    p = sub.add_parser(
        "render",
        help="draw what one ego sees at one frame (segmentation, detections, top-down view)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_raw_argument(p)
    p.add_argument("--file", required=True, metavar="NAME",
                   help="raw split file: a name like students001.txt or a path relative to "
                        "the raw directory like univ/test/students001.txt")
    p.add_argument("--ego", required=True, type=int, metavar="ID", help="ego pedestrian id")
    p.add_argument("--frame", required=True, type=int, metavar="F", help="frame id")
    p.add_argument("--out", required=True, metavar="PNG", help="output PNG file")
    p.add_argument("--force", action="store_true", help="replace an existing --out file")
    p.add_argument("--seed", type=int, default=0, help="perception seed (default 0)")
    p.add_argument("--json", action="store_true",
                   help="print a JSON summary of what the ego sees")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Handle ``t2fpv-bench render``."""
    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise BenchError(f"--out {out}: expected a .png file name")
    from t2fpv_bench.atomic import check_output_file

    check_output_file(out, "--out", force=args.force)  # checked up front, before the render
    from t2fpv_bench.perception import PerceptionParams
    from t2fpv_bench.perception.figure import find_raw_file, locate, render_scene, write_png_atomic
    from t2fpv_bench.raw import FOLDS, read_split_file, resolve_raw_dir

    raw_dir = resolve_raw_dir(args.raw)
    path, name = find_raw_file(raw_dir, args.file)
    traj = read_split_file(path, name)
    col, row = locate(traj, args.ego, args.frame)
    params = PerceptionParams()
    noise, record = None, None
    fold = name.split("/")[0]
    if fold in FOLDS:
        from t2fpv_bench.card.kalman_fit import read_fold_noise

        print(f"t2fpv-bench: estimating fold {fold}'s Kalman noise from its train split",
              file=sys.stderr)
        noise, record = read_fold_noise(raw_dir, fold, params, args.seed)
    picture, summary = render_scene(traj, col, row, params, args.seed, noise)
    if record is not None:
        summary["kalman_noise"] = {"fold": fold, **record}
    write_png_atomic(out, picture)
    summary["out"] = str(out)
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"wrote {out}: {len(summary['visible_pixels'])} pedestrians visible, "
              f"{len(summary['detections'])} detections, {len(summary['tracks'])} tracks")
    return 0
