"""``rov-hil``: the hardware-in-the-loop simulator's command line.

    rov-hil demo  [--scenario NAME] [--duration S] [--lockstep] [--out DIR] [--can IFACE:CH]
    rov-hil serve [--scenario NAME] --can IFACE:CH [--pty-link PATH] [--truth FILE]
    rov-hil paper [--out DIR] [--case NAME ...] [--no-plots]
    rov-hil scenarios
    rov-hil soak [--duration S] ...   (docs/reliability.md)

Bad input (a malformed config, an unknown case) ends with a one-line error and exit
status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

from controller.config.loader import ConfigError
from firmware_iface.errors import LinkError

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


def _cmd_demo(args: argparse.Namespace) -> int:
    from hil_sim.demo import default_out_dir, run_demo
    from hil_sim.demo_metrics import format_summary
    from hil_sim.scenario import load_scenario

    sc = load_scenario(args.scenario)  # a bad name is a clean error before anything starts
    out = Path(args.out) if args.out else default_out_dir()
    if args.duration is not None and not 0.0 < args.duration <= 7200.0:
        print("rov-hil demo: --duration must be in (0, 7200] s", file=sys.stderr)
        return 2
    if args.can and not args.can.startswith("virtual:"):
        return _demo_processes(args, out)
    clock = "lockstep" if args.lockstep else "real time"
    dur = args.duration if args.duration is not None else sc.duration_s
    print(f"rov-hil demo: scenario {sc.name} ({sc.description}), {dur:g} s, {clock}; "
          f"service and simulator in one process over a pty and a virtual CAN bus -> {out}",
          file=sys.stderr, flush=True)  # fmt: skip
    mav = False if args.no_mavlink else None
    summary = run_demo(args.scenario, out, lockstep=args.lockstep, duration_s=args.duration,
                       plots=not args.no_plots, mavlink=mav)  # fmt: skip
    print(format_summary(summary))
    print(f"\nwritten: {out}/summary.json, run.csv, can.log"
          + (", tracking.png, thrusters.png, controller.png, lateness.png"
             if not args.no_plots else ""))  # fmt: skip
    return 0


def _demo_processes(args: argparse.Namespace, out: Path) -> int:
    """Simulator and service as separate processes on a real CAN bus."""
    import json
    import subprocess

    from hil_sim.demo_metrics import summarise_files
    from hil_sim.scenario import load_scenario

    sc = load_scenario(args.scenario)
    out.mkdir(parents=True, exist_ok=True)
    dur = args.duration if args.duration is not None else sc.duration_s
    link = out / "board.pty"
    py = sys.executable
    t0 = time.monotonic()
    sim = subprocess.Popen([py, "-m", "hil_sim.cli", "serve", "--scenario", args.scenario,
                            "--can", args.can, "--pty-link", str(link), "--truth",
                            str(out / "truth.csv"), "--duration", str(dur + 5.0)])  # fmt: skip
    try:
        while not link.is_symlink():
            if sim.poll() is not None or time.monotonic() - t0 > 30.0:
                print("rov-hil demo: the simulator did not start", file=sys.stderr)
                return 1
            time.sleep(0.05)
        ctl = subprocess.run([py, "-m", "controller.cli", "run", "--serial", str(link), "--can",
                              args.can, "--record", str(out), "--can-log",
                              str(out / "can.log"), "--scenario", args.scenario,
                              "--duration", str(dur)], check=False)  # fmt: skip
    finally:
        if sim.poll() is None:
            sim.terminate()
        sim.wait(timeout=20)
    if ctl.returncode != 0:
        print(f"rov-hil demo: rov-controller exited with {ctl.returncode}", file=sys.stderr)
        return 1
    summary = summarise_files(out / "run.csv", out / "truth.csv", sc, time.monotonic() - t0)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary["dof"], indent=1))
    return 0


def _cmd_serve(args: argparse.Namespace) -> int:
    from hil_sim.serve import serve

    iface, sep, channel = (args.can or "").partition(":")
    if not sep or not iface or not channel:
        print("rov-hil serve: --can INTERFACE:CHANNEL is required (e.g. socketcan:vcan0, "
              "udp_multicast:239.74.163.2)", file=sys.stderr)  # fmt: skip
        return 2
    return serve(args.scenario, iface, channel,
                 pty_link=Path(args.pty_link) if args.pty_link else None,
                 duration_s=args.duration,
                 truth_path=Path(args.truth) if args.truth else None)  # fmt: skip


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from hil_sim.scenario import load_scenario, scenario_names

    for name in scenario_names():
        sc = load_scenario(name)
        print(f"{name:<18} {sc.duration_s:6.0f} s  {sc.description}")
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
    d = sub.add_parser("demo", help="run a scenario: simulator + control service (the main job)")
    d.add_argument("--scenario", default="default", help="config/scenarios/NAME.toml")
    d.add_argument("--duration", type=float, help="simulated seconds (default: the scenario's)")
    d.add_argument("--lockstep", action="store_true", help="one simulated clock, as fast as the "
                   "CPU allows (default: real time)")  # fmt: skip
    d.add_argument("--out", help="output folder (default: runs/<UTC timestamp>)")
    d.add_argument("--can", help="python-can INTERFACE:CHANNEL; not virtual: separate processes")
    d.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    d.add_argument("--no-mavlink", action="store_true", help="no telemetry to a ground station "
                   "(default: udpout 127.0.0.1:14550 in real time)")  # fmt: skip
    d.set_defaults(func=_cmd_demo)
    v = sub.add_parser("serve", help="the simulator alone, in real time, for a separate service")
    v.add_argument("--scenario", default="default")
    v.add_argument("--can", help="python-can INTERFACE:CHANNEL for the drivers")
    v.add_argument("--pty-link", help="publish the board's pty as this symlink")
    v.add_argument("--duration", type=float, help="seconds (default: the scenario's)")
    v.add_argument("--truth", help="write the true state to this CSV at the end")
    v.set_defaults(func=_cmd_serve)
    sub.add_parser("soak", help="lockstep soak (memory, drift, bounds); see --help of it",
                   add_help=False)  # fmt: skip
    ls = sub.add_parser("scenarios", help="list the shipped scenarios")
    ls.set_defaults(func=_cmd_scenarios)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["soak"]:  # the soak has its own options (python -m hil_sim.soak --help)
        from hil_sim.soak import main as soak_main

        return soak_main(argv[1:])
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
    except LinkError as exc:
        print(f"rov-hil: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("rov-hil: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
