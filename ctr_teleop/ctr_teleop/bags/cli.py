"""`ctr-bag info|report|recover BAG`: describe, analyse or repair a recorded session (no ROS needed)."""

from __future__ import annotations

import argparse
import sys

from .errors import BagError, IncompleteBagError
from .info import format_info
from .reader import open_bag
from .recover import recover_bag


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="ctr-bag", description=__doc__)
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("info", help="topics, types, counts, duration, start/end, size (like ros2 bag info)")
    p.add_argument("bag")
    p.add_argument("--salvage", action="store_true", help="describe an unclosed bag from what can be read")
    p = sub.add_parser("report", help="Markdown summary + PNG plots (tracking error, joints, rates)")
    p.add_argument("bag")
    p.add_argument("-o", "--output", help="output folder (default: BAG/report)")
    p.add_argument("--tolerance", type=float, default=1e-3, help="tracking tolerance in metres (default 0.001)")
    p = sub.add_parser("recover", help="make a bag whose recorder was killed readable again")
    p.add_argument("bag")
    args = ap.parse_args(argv)
    try:
        if args.cmd == "info":
            try:
                bag = open_bag(args.bag, salvage=args.salvage)
            except IncompleteBagError as exc:
                print(f"error: {exc} (or use `ctr-bag info --salvage` to see what is readable)", file=sys.stderr)
                return 3
            print(format_info(bag.info))
        elif args.cmd == "report":
            from .report import make_report

            rep = make_report(args.bag, args.output, args.tolerance)
            print(rep.text)
            print(f"written: {rep.markdown}" + "".join(f", {p.name}" for p in rep.plots))
        else:
            print(recover_bag(args.bag).summary())
    except BagError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
