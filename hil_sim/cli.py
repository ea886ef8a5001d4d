"""rov-hil: the Ariana-I hardware-in-the-loop simulator.

The simulated vehicle (the paper's 6-DOF model, its sea, the sensor board on a serial
port and the thruster drivers on a CAN bus) driven by the real control service, which
cannot tell it from the vehicle. Bad input (a malformed config, an unknown scenario or
case) ends with a one-line error and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from controller import version
from controller.config import ConfigError
from firmware_iface.errors import LinkError

if TYPE_CHECKING:
    from controller.config import SystemConfig
    from hil_sim.scenario import ScenarioConfig

log = logging.getLogger("rov.hil")

EXAMPLES = """examples:
  rov-hil demo                                 the main job: the default scenario, real time
  rov-hil demo --mavlink udpout:127.0.0.1:14560 --sysid 2 --config my-vehicle.toml
  rov-hil demo --scenario current_buoyancy --lockstep --duration 60 --out runs/cb
  rov-hil scenarios                            list the shipped scenarios
  rov-hil paper --out runs/paper               the paper's Section V simulation
  rov-hil serve --can socketcan:vcan0 --pty-link /tmp/board     for a separate service
  rov-hil soak --duration 3600                 an hour in lockstep: memory, drift, bounds
  rov-hil sweep --scenario heavy_vehicle --seeds 20 --out runs/sweep    RAFSMC against the PID"""


def _cmd_paper(args: argparse.Namespace) -> int:
    from hil_sim.paper import PAPER_CASES, RUN_MODES, format_table, run_paper
    from hil_sim.progress import Progress

    cases = tuple(args.case) if args.case else PAPER_CASES
    for c in cases:
        if c not in PAPER_CASES:
            print(f"rov-hil paper: unknown case {c!r} (choose from {', '.join(PAPER_CASES)})",
                  file=sys.stderr)  # fmt: skip
            return 2
    out = Path(args.out)
    t0 = time.monotonic()
    n_runs = len(cases) * len(RUN_MODES) * 2
    print(f"Section V heave run: {len(cases)} controllers × {len(RUN_MODES)} modes, 60 s each, "
          f"and the start-offset study ({n_runs} runs) ...", file=sys.stderr,
          flush=True)  # fmt: skip
    prog = Progress("rov-hil paper", n_runs, "runs", period_s=0.0)
    results = run_paper(out, cases, plots=not args.no_plots, progress=prog)
    print(format_table(results))
    print(f"\nresults: {out / 'results.json'}")
    for p in results.get("figures", []):
        print(f"figure:  {p}")
    print(f"({time.monotonic() - t0:.1f} s wall)")
    return 0


def _out_dir(args: argparse.Namespace) -> Path | None:
    """The demo's folder: a new runs/<UTC time>/ by default; a given --out must not hold a
    previous run (nothing is overwritten)."""
    from controller.service.records import new_run_dir

    if not args.out:
        return new_run_dir(Path("runs"))
    out = Path(args.out)
    if (out / "run.csv").exists() or (out / "summary.json").exists():
        print(f"rov-hil demo: {out} already holds a run (run.csv, summary.json); give a new "
              "--out or leave it out for runs/<UTC time>/", file=sys.stderr)  # fmt: skip
        return None
    return out


def _cmd_demo(args: argparse.Namespace) -> int:
    from hil_sim.demo import run_demo
    from hil_sim.demo_metrics import format_summary
    from hil_sim.scenario import load_scenario

    if args.replay:
        return _replay(args)
    sc = load_scenario(args.scenario)  # a bad name is a clean error before anything starts
    if args.duration is not None and not 0.0 < args.duration <= 7200.0:
        print("rov-hil demo: --duration must be in (0, 7200] s", file=sys.stderr)
        return 2
    out = _out_dir(args)
    if out is None:
        return 2
    if args.can and not args.can.startswith("virtual:"):
        return _demo_processes(args, out)
    clock = "lockstep" if args.lockstep else "real time"
    dur = args.duration if args.duration is not None else sc.duration_s
    system = _demo_config(args, sc)
    mav = False if args.no_mavlink else (True if args.mavlink else None)
    link = "no ground-station link"
    if mav is not False and system.mavlink.enabled and (mav or not args.lockstep):
        m = system.mavlink
        link = f"MAVLink {m.address} as system {m.source_system}"
    print(f"rov-hil demo: scenario {sc.name} ({sc.description}), {dur:g} s, {clock}; "
          f"service and simulator in one process over a pty and a CAN socket pair; {link} "
          f"-> {out}", file=sys.stderr, flush=True)  # fmt: skip
    summary = run_demo(args.scenario, out, lockstep=args.lockstep, duration_s=args.duration,
                       plots=not args.no_plots, mavlink=mav, system=system,
                       mavlink_tlog=not args.no_tlog, controller=args.controller)  # fmt: skip
    print(format_summary(summary))
    tlog = ", vehicle.tlog" if (out / "vehicle.tlog").exists() else ""
    print(f"\nwritten: {out}/summary.json, run.csv, can.log{tlog}"
          + (", tracking.png, thrusters.png, controller.png, fhat.png, lateness.png"
             if not args.no_plots else ""))  # fmt: skip
    return 0


def _replay(args: argparse.Namespace) -> int:
    import json

    from hil_sim.campaign.cli import replay_episode

    out = _out_dir(args)
    if out is None:
        return 2
    print(f"rov-hil demo: replaying {args.replay} in the lockstep HIL -> {out}", file=sys.stderr,
          flush=True)  # fmt: skip
    row = replay_episode(args.replay, out, plots=not args.no_plots)
    (out / "episode.json").write_text(json.dumps(row, indent=2, default=str) + "\n")
    print(json.dumps({k: v for k, v in row.items() if k.startswith(("rms_", "status"))},
                     indent=1))  # fmt: skip
    print(f"\nwritten: {out}/episode.json, run.csv, can.log")
    return 0


def _demo_config(args: argparse.Namespace, sc: ScenarioConfig) -> SystemConfig:
    """The vehicle config of the demo: ``--config`` (else the scenario's, else the shipped
    one) with ``--mavlink`` and ``--sysid`` applied and checked as the file is."""
    from controller.config import Override, load_system_config
    from hil_sim.demo import vehicle_config_path

    path = Path(args.config) if args.config else vehicle_config_path(sc)
    ov: dict[str, Override] = {}
    if args.mavlink:
        ov["mavlink.enabled"] = Override(True, "--mavlink")
        ov["mavlink.address"] = Override(args.mavlink, "--mavlink")
    if args.sysid is not None:
        ov["mavlink.source_system"] = Override(args.sysid, "--sysid")
    return load_system_config(path, ov)


#: the simulator's SCHED_FIFO priority in the two-process demo (if permitted): it stands for
#: hardware with its own CPUs, so other work on the machine must not starve it; below the
#: service's default 20 ([service] fifo_priority), so it never preempts the control loop
SIM_FIFO_PRIORITY = 10


def _demo_processes(args: argparse.Namespace, out: Path) -> int:
    """Simulator and service as separate processes on a real CAN bus."""
    import json
    import subprocess

    from controller.guidance.mission import dump_mission
    from hil_sim.demo_metrics import summarise_files
    from hil_sim.scenario import load_scenario

    sc = load_scenario(args.scenario)
    out.mkdir(parents=True, exist_ok=True)
    dur = args.duration if args.duration is not None else sc.duration_s
    link = out / "board.pty"
    mission = out / "mission.toml"
    mission.write_text(dump_mission(sc.mission))
    py = sys.executable
    t0 = time.monotonic()
    sim_can = ctl_can = args.can
    sim_fds: tuple[int, ...] = ()
    ctl_fds: tuple[int, ...] = ()
    ends: list[Any] = []
    if args.can in ("socketpair", "socketpair:"):
        # a socket pair made here, one end for each process (no root, no SocketCAN)
        from firmware_iface.pair_bus import socket_pair

        ends = list(socket_pair())
        sim_fds, ctl_fds = (ends[0].fileno(),), (ends[1].fileno(),)
        sim_can, ctl_can = f"socketpair:{sim_fds[0]}", f"socketpair:{ctl_fds[0]}"
    sim = subprocess.Popen([py, "-m", "hil_sim.cli", "serve", "--scenario", args.scenario,
                            "--can", sim_can, "--pty-link", str(link), "--truth",
                            str(out / "truth.csv"), "--duration", str(dur + 5.0),
                            "--fifo-priority", str(SIM_FIFO_PRIORITY)],
                           pass_fds=sim_fds)  # fmt: skip
    if ends:
        ends[0].close()  # the simulator holds its end now
    try:
        while not link.is_symlink():
            if sim.poll() is not None or time.monotonic() - t0 > 30.0:
                print("rov-hil demo: the simulator did not start", file=sys.stderr)
                return 1
            time.sleep(0.05)
        extra = ["--config", args.config] if args.config else []
        if args.mavlink:
            extra += ["--mavlink", args.mavlink]
        if args.sysid is not None:
            extra += ["--sysid", str(args.sysid)]
        if not args.no_tlog:
            extra += ["--tlog", str(out / "vehicle.tlog")]
        ctl = subprocess.run([py, "-m", "controller.cli", "run", "--serial", str(link), "--can",
                              ctl_can, "--record", str(out / "service"), "--can-log", "log",
                              "--mission", str(mission), "--duration", str(dur), *extra],
                             check=False, pass_fds=ctl_fds)  # fmt: skip
    finally:
        for end in ends:
            end.close()
        if sim.poll() is None:
            sim.terminate()
        sim.wait(timeout=20)
    if ctl.returncode != 0:
        print(f"rov-hil demo: rov-controller exited with {ctl.returncode}", file=sys.stderr)
        return 1
    (run_dir,) = sorted((out / "service").iterdir())
    summary = summarise_files(run_dir / "run.csv", out / "truth.csv", sc, time.monotonic() - t0)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary["dof"], indent=1))
    print(f"\nwritten: {out}/summary.json, truth.csv, {run_dir}/run.csv, can.log")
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
                 truth_path=Path(args.truth) if args.truth else None,
                 fifo_priority=args.fifo_priority)  # fmt: skip


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from hil_sim.scenario import load_scenario, scenario_names

    names = scenario_names()
    if not names:
        print("rov-hil scenarios: no scenario is shipped (the installed package is incomplete)",
              file=sys.stderr)  # fmt: skip
        return 1
    for name in names:
        sc = load_scenario(name)
        print(f"{name:<18} {sc.duration_s:6.0f} s  {sc.description}")
    return 0


def _cmd_campaign(args: argparse.Namespace) -> int:
    from hil_sim.campaign.cli import cmd_campaign

    return cmd_campaign(args)


def _cmd_tune(args: argparse.Namespace) -> int:
    from hil_sim.campaign.tune import cmd_tune

    return cmd_tune(args)


def _cmd_sweep(args: argparse.Namespace) -> int:
    from hil_sim.sweep import run_command

    return run_command(args)


def _cmd_soak(args: argparse.Namespace) -> int:
    from hil_sim.soak import run_command

    return run_command(args)


def build_parser() -> argparse.ArgumentParser:
    from hil_sim import soak, sweep

    fmt = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(prog="rov-hil", description=__doc__, epilog=EXAMPLES,
                                     formatter_class=fmt)  # fmt: skip
    parser.add_argument("--version", action="version", version=f"%(prog)s {version()}")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    d = sub.add_parser("demo", help="run a scenario: simulator + control service (the main job)",
                       description="Run one scenario: the simulated vehicle and the real control "
                       "service over a pseudo-terminal and a CAN bus. Writes summary.json, the "
                       "run record, the CAN log and plots into a new folder.",
                       formatter_class=fmt)  # fmt: skip
    d.add_argument("--scenario", default="default", metavar="NAME",
                   help="a shipped scenario (rov-hil scenarios) or a .toml path")  # fmt: skip
    d.add_argument("--duration", type=float, metavar="S",
                   help="simulated seconds (default: the scenario's)")  # fmt: skip
    d.add_argument("--lockstep", action="store_true", help="one simulated clock, as fast as the "
                   "CPU allows, deterministic for a seed (default: real time)")  # fmt: skip
    d.add_argument("--out", metavar="DIR", help="output folder, new or empty (default: "
                   "runs/<UTC time>/)")  # fmt: skip
    d.add_argument("--can", metavar="IFACE:CH", help="python-can bus; anything but virtual runs "
                   "simulator and service as two processes (socketpair: over a socket pair "
                   "made by the demo, no root needed)")  # fmt: skip
    d.add_argument("--controller", metavar="KIND", choices=("rafsmc", "afsmc2", "smc", "pid"),
                   help="fly this law with its gains from the vehicle file (default: its "
                   "[controller] kind)")  # fmt: skip
    d.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    d.add_argument("--no-mavlink", action="store_true", help="no telemetry to a ground station "
                   "(default: udpout 127.0.0.1:14550 in real time)")  # fmt: skip
    d.add_argument("--replay", metavar="DIR:EPISODE_ID", help="a campaign's episode again, in "
                   "the full lockstep HIL over the serial and CAN path")  # fmt: skip
    d.add_argument("--mavlink", metavar="ADDR", help="the ground-station link, e.g. "
                   "udpout:127.0.0.1:14560 or udpin:0.0.0.0:14550 (also in --lockstep)")
    d.add_argument("--sysid", type=int, metavar="N", help="MAVLink system id (two demos on "
                   "one machine: different ids and addresses)")  # fmt: skip
    d.add_argument("--config", metavar="FILE", help="vehicle config (default: the scenario's "
                   "or the shipped config/ariana-i.toml), e.g. one with a signing key")
    d.add_argument("--no-tlog", action="store_true", help="no vehicle.tlog (the vehicle's own "
                   "MAVLink log) in the output folder")  # fmt: skip
    d.set_defaults(func=_cmd_demo)

    ls = sub.add_parser("scenarios", help="list the shipped scenarios",
                        description="List the shipped scenarios with their length and purpose.")
    ls.set_defaults(func=_cmd_scenarios)

    p = sub.add_parser("paper", help="reproduce the paper's Section V simulation",
                       description="The paper's Section V heave case for RAFSMC, AFSMC2 and SMC, "
                       "with ideal and saturated thrusters, and a start-offset study: a table, "
                       "results.json and the paper's figures (docs/paper-reproduction.md).",
                       formatter_class=fmt)  # fmt: skip
    p.add_argument("--out", default="runs/paper", metavar="DIR",
                   help="output folder (default: runs/paper)")  # fmt: skip
    p.add_argument("--case", action="append", metavar="NAME",
                   help="run only this case (repeatable): rafsmc, afsmc2, smc")  # fmt: skip
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=_cmd_paper)

    v = sub.add_parser("serve", help="the simulator alone, in real time, for a separate service",
                       description="The simulated vehicle alone, on the wall clock: the board "
                       "on a new pseudo-terminal, the drivers on the given CAN bus. Runs until "
                       "the duration ends or SIGTERM/SIGINT.", formatter_class=fmt)  # fmt: skip
    v.add_argument("--scenario", default="default", metavar="NAME")
    v.add_argument("--can", metavar="IFACE:CH", help="python-can bus for the drivers, e.g. "
                   "socketcan:vcan0")  # fmt: skip
    v.add_argument("--pty-link", metavar="PATH", help="publish the board's pty as this symlink")
    v.add_argument("--duration", type=float, metavar="S", help="seconds (default: the scenario's)")
    v.add_argument("--truth", metavar="FILE", help="write the true state to this CSV at the end")
    v.add_argument("--fifo-priority", type=int, default=0, metavar="N",
                   help="SCHED_FIFO priority of the simulator if permitted (default 0: none)")
    v.set_defaults(func=_cmd_serve)

    c = sub.add_parser("campaign", help="many perturbed episodes on Ray: robustness envelopes",
                       description="Draw N episodes per controller from a campaign file "
                       "(distributions of model error, sea, sensors, failures), run them on "
                       "Ray (a local instance by default, or a cluster) and write "
                       "episodes.parquet, summary.json and the envelope plots "
                       "(docs/campaigns.md).", formatter_class=fmt)  # fmt: skip
    from hil_sim.campaign.cli import add_campaign_arguments

    add_campaign_arguments(c)
    c.set_defaults(func=_cmd_campaign)

    tu = sub.add_parser("tune", help="search a controller's gains against a campaign (optuna)",
                        description="Search the gains of one control law with optuna, each "
                        "trial a small campaign on Ray; writes gains.toml (rov-controller run "
                        "--gains FILE), tune.json and objective.png.",
                        formatter_class=fmt)  # fmt: skip
    from hil_sim.campaign.tune import add_tune_arguments

    add_tune_arguments(tu)
    tu.set_defaults(func=_cmd_tune)

    w = sub.add_parser("sweep", help="lockstep episodes over scenarios × controllers × seeds",
                       description=sweep.__doc__, formatter_class=fmt)  # fmt: skip
    sweep.add_arguments(w)
    w.set_defaults(func=_cmd_sweep)

    s = sub.add_parser("soak", help="lockstep soak: memory, drift, adaptive bounds",
                       description=soak.__doc__, formatter_class=fmt)  # fmt: skip
    soak.add_arguments(s)
    s.set_defaults(func=_cmd_soak)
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
    except LinkError as exc:
        print(f"rov-hil: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("rov-hil: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
