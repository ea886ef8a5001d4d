"""The controller gains a ground station may change live (MAVLink parameter protocol).

Only gains that are safe to change while the loop runs are exposed, those of the law in
use (docs/mavlink.md has the table):

* sliding-mode laws (RAFSMC, AFSMC2, SMC): K, Λ, Φ per DOF, named ``<LAW>_K_<DOF>``,
  ``<LAW>_LAM_<DOF>``, ``<LAW>_PHI_<DOF>`` (e.g. ``RAFSMC_K_Z``);
* PID: Kp, Ki, Kd per DOF, ``PID_KP_<DOF>`` … (Ki scales the error integrated from now
  on: the integral term already holds Ki ∫e, so a new Ki does not make the output jump).

Each gain stays within ``[configured / f, configured × f]`` (``param_range_factor`` f): the
file is the reviewed tuning, a live change a trim around it. A gain configured at 0 stays
0. Values are not persisted: a restart goes back to the file.

:meth:`GainTable.apply` writes the law's arrays and must run on the loop's thread
(``service.submit``); :meth:`GainTable.value` may be read from any thread.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.control.laws import ControlLaw
from controller.dof import DOF_NAMES
from controller.supervision.modes import CommandResult, ResultCode

__all__ = ["GainParam", "GainTable", "param_name"]

#: MAVLink param_id is 16 characters at most.
PARAM_ID_LEN = 16

#: MAVLink's short name of each tunable gain (the law's attribute otherwise, upper case).
_SHORT = {"lam": "LAM", "phi": "PHI", "k": "K", "kp": "KP", "ki": "KI", "kd": "KD"}


def param_name(law: str, gain: str, dof: int) -> str:
    """``RAFSMC_K_Z``: the law's kind, the gain, the DOF, upper case (≤ 16 characters)."""
    name = f"{law}_{gain}_{DOF_NAMES[dof]}".upper()
    assert len(name) <= PARAM_ID_LEN, name
    return name


@dataclass(frozen=True)
class GainParam:
    """One live gain: its MAVLink name, the law attribute and DOF, bounds and unit."""

    name: str
    attr: str  # the law's array: k, lam, phi, kp, ki, kd
    dof: int
    configured: float
    lo: float
    hi: float
    unit: str


class GainTable:
    """The live gains of ``law``, each bounded by ``range_factor`` around its configured value."""

    def __init__(self, law: ControlLaw, range_factor: float) -> None:
        self.law = law
        kind = law.kind.value
        params = []
        for attr, unit in law.TUNABLE:
            gain = _SHORT.get(attr, attr.upper())
            arr = law.gain(attr)
            for i in range(len(DOF_NAMES)):
                v = float(arr[i])
                params.append(
                    GainParam(
                        param_name(kind, gain, i), attr, i, v, v / range_factor,
                        v * range_factor, unit,
                    )
                )  # fmt: skip
        self.params: tuple[GainParam, ...] = tuple(params)
        self.index: dict[str, int] = {p.name: i for i, p in enumerate(self.params)}

    def __len__(self) -> int:
        return len(self.params)

    def find(self, name: str) -> GainParam | None:
        i = self.index.get(name)
        return None if i is None else self.params[i]

    def value(self, p: GainParam) -> float:
        """The gain in use now (read from the law's array)."""
        return float(self.law.gain(p.attr)[p.dof])

    def check(self, p: GainParam, value: float) -> str | None:
        """Why ``value`` is refused for ``p``, or None."""
        if not math.isfinite(value):
            return f"{p.name}: {value} is not a finite number"
        # MAVLink carries float32: accept the configured bounds to float32 precision
        tol = 1e-6 * max(abs(p.lo), abs(p.hi), 1e-30)
        if not (p.lo - tol <= value <= p.hi + tol):
            return f"{p.name} {value:g} refused: outside [{p.lo:g}, {p.hi:g}]"
        return None

    def apply(self, p: GainParam, value: float) -> CommandResult:
        """Write ``value`` into the law (on the loop's thread); refused outside the bounds.

        The law keeps its derived copies (1/φ, a kernel's gain matrix) consistent.
        """
        why = self.check(p, value)
        if why is not None:
            return CommandResult(False, why, ResultCode.DENIED_BAD_REQUEST)
        v = min(max(float(value), p.lo), p.hi)
        self.law.set_gain(p.attr, p.dof, v)
        return CommandResult(True, f"{p.name} = {v:g}", ResultCode.ACCEPTED)
