"""``rov-hil``: the hardware-in-the-loop simulator's command line.

    rov-hil paper [--out DIR] [--case NAME ...] [--no-plots]

Bad input (a malformed config, an unknown case) ends with a one-line error and exit
status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

from controller.configfile import ConfigError

log = logging.getLogger("rov-hil")


def _cmd_paper(args: argparse.Namespace) -> int:
    from hil_sim.paper import PAPER_CASES, format_table, run_paper

    cases = tuple(args.case) if args.case else PAPER_CASES
    for c in cases:
        if c not in PAPER_CASES:
            print(f"rov-hil paper: unknown case {c!r} (choose from {', '.join(PAPER_CASES)})",
                  file=sys.stderr)  # fmt: skip
            return 2
    out = Path(args.out)
    t0 = time.monotonic()
    print(f"Section V heave run: {len(cases)} controllers × (ideal, saturated), 60 s each ...",
          flush=True)  # fmt: skip
    results = run_paper(out, cases, plots=not args.no_plots)
    print(format_table(results))
    print(f"\nresults: {out / 'results.json'}")
    for p in results.get("figures", []):
        print(f"figure:  {p}")
    print(f"({time.monotonic() - t0:.1f} s wall)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rov-hil", description=__doc__.split("\n\n")[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("paper", help="reproduce the paper's Section V simulation")
    p.add_argument("--out", default="runs/paper", help="output folder (default: runs/paper)")
    p.add_argument("--case", action="append", help="run only this case (repeatable)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=_cmd_paper)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    try:
        return int(args.func(args))
    except ConfigError as exc:
        print(f"rov-hil: configuration error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rov-hil: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
