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

from controller.control.laws import _RAFSMC_ROWS, ControlLaw, Pid, Rafsmc, _SlidingBase
from controller.dof import DOF_NAMES
from controller.supervision.modes import CommandResult, ResultCode

__all__ = ["GainParam", "GainTable", "param_name"]

#: MAVLink param_id is 16 characters at most.
PARAM_ID_LEN = 16

_SLIDING = (("K", "k", "m/s² | rad/s²"), ("LAM", "lam", "1/s"), ("PHI", "phi", "m/s | rad/s"))
_PID = (("KP", "kp", "N/m | N·m/rad"), ("KI", "ki", "N/(m·s) | N·m/(rad·s)"),
        ("KD", "kd", "N·s/m | N·m·s/rad"))  # fmt: skip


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
        families: tuple[tuple[str, str, str], ...] = ()
        if isinstance(law, _SlidingBase):
            families = _SLIDING
        elif isinstance(law, Pid):
            families = _PID
        kind = law.kind.value
        params = []
        for gain, attr, unit in families:
            arr = getattr(law, attr)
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
        return float(getattr(self.law, p.attr)[p.dof])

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

        Keeps every copy consistent: ``inv_phi`` with ``phi``, and Rafsmc's kernel gain
        matrix ``_gains`` (rows :data:`controller.control.laws._RAFSMC_ROWS`) with k, lam, phi.
        """
        why = self.check(p, value)
        if why is not None:
            return CommandResult(False, why, ResultCode.DENIED_BAD_REQUEST)
        v = min(max(float(value), p.lo), p.hi)
        law = self.law
        getattr(law, p.attr)[p.dof] = v
        if p.attr == "phi" and isinstance(law, _SlidingBase):
            law.inv_phi[p.dof] = 1.0 / v
        if isinstance(law, Rafsmc) and p.attr in _RAFSMC_ROWS:
            law._gains[_RAFSMC_ROWS.index(p.attr), p.dof] = v
        return CommandResult(True, f"{p.name} = {v:g}", ResultCode.ACCEPTED)
