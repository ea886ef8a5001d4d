"""A MAVProxy module that runs a scripted session through MAVProxy's own commands.

Loaded by tests/mavlink/test_mavproxy.py (``--load-module=rov_session`` with this folder
on PYTHONPATH): it waits for the vehicle's parameters, then types each command of
``ROV_SESSION_SCRIPT`` (JSON: [[command, what to wait for], ...]) as a user would, waits
until MAVProxy itself shows the result (its armed flag, its flight mode, the parameter's
new value), and writes what happened and when to ``ROV_SESSION_REPORT`` (one JSON object
per line), then exits MAVProxy. It judges nothing: the test does.
"""

from __future__ import annotations

import json
import os
import time

from MAVProxy.modules.lib import mp_module

#: Each wait ends after this long (s): the test reports it as a timeout.
STEP_TIMEOUT_S = 10.0


class RovSession(mp_module.MPModule):
    def __init__(self, mpstate):
        super().__init__(mpstate, "rov_session", "scripted test session")
        self.steps = json.loads(os.environ["ROV_SESSION_SCRIPT"])
        self.report = open(os.environ["ROV_SESSION_REPORT"], "a", buffering=1)  # noqa: SIM115
        self.i = -1  # -1: waiting for the parameters
        self.step_t = time.time()
        self.done = False
        self.event("loaded")

    def event(self, what: str, **kw: object) -> None:
        self.report.write(json.dumps({"t": time.time(), "event": what, **kw}) + "\n")

    def params_loaded(self) -> bool:
        pm = self.module("param")
        if pm is None:
            return False
        for ps in pm.pstate.values():
            if ps.mav_param_count and len(ps.mav_param_set) >= ps.mav_param_count:
                return True
        return False

    def satisfied(self, wait: list[object]) -> bool:
        kind, value = wait[0], wait[1]
        st = self.mpstate.status
        if kind == "armed":
            return bool(st.armed) == bool(value)
        if kind == "mode":
            return st.flightmode == value
        if kind == "param":
            name, want = str(value), float(wait[2])  # type: ignore[arg-type]
            got = self.mpstate.functions.get_mav_param(name, None)
            return got is not None and abs(float(got) - want) < 1e-4 * max(1.0, abs(want))
        return False

    def idle_task(self) -> None:
        if self.done:
            return
        now = time.time()
        if self.i == -1:
            if self.params_loaded():
                self.event("params_loaded")
                self.next(now)
            elif now - self.step_t > STEP_TIMEOUT_S:
                self.event("timeout", step="params")
                self.finish()
            return
        cmd, wait = self.steps[self.i]
        if self.satisfied(wait):
            self.event("ok", command=cmd)
            self.next(now)
        elif now - self.step_t > STEP_TIMEOUT_S:
            self.event("timeout", command=cmd, armed=bool(self.mpstate.status.armed),
                       mode=self.mpstate.status.flightmode)
            self.finish()

    def next(self, now: float) -> None:
        self.i += 1
        self.step_t = now
        if self.i >= len(self.steps):
            self.finish()
            return
        cmd = self.steps[self.i][0]
        self.event("command", command=cmd)
        self.mpstate.functions.process_stdin(cmd)

    def finish(self) -> None:
        self.done = True
        self.event("finished")
        self.report.close()
        self.mpstate.status.stop_event.set()  # MAVProxy exits


def init(mpstate):
    return RovSession(mpstate)
