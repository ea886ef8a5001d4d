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

import enum
import math
from dataclasses import dataclass

from controller.config.gcs import ButtonFunction, MavlinkConfig
from controller.control.laws import ControlLaw
from controller.dof import DOF_NAMES
from controller.supervision.modes import CommandResult, ResultCode

__all__ = [
    "GainParam",
    "GainTable",
    "ParamKind",
    "ParamSpec",
    "ParamTable",
    "gain_specs",
    "param_name",
    "vehicle_params",
]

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


# --------------------------------------------------------------------------- the table


class ParamKind(enum.Enum):
    """Who owns a parameter's value."""

    GAIN = "gain"  # a live gain of the law: set on the loop's thread (GainTable.apply)
    LOCAL = "local"  # the bridge's own (joystick buttons and gain): set at once
    READ_ONLY = "read_only"  # reported for ground stations, set in the vehicle's config


#: MAV_PARAM_TYPE values (common.xml) and the integer range of each integer type.
REAL32 = 9
INT_TYPES: dict[int, tuple[int, int]] = {
    1: (0, 255), 2: (-128, 127), 3: (0, 65535), 4: (-32768, 32767),
    5: (0, 2**32 - 1), 6: (-(2**31), 2**31 - 1),
}  # fmt: skip
TYPE_NAMES = {1: "UINT8", 2: "INT8", 3: "UINT16", 4: "INT16", 5: "UINT32", 6: "INT32",
              9: "REAL32"}  # fmt: skip


@dataclass(frozen=True)
class ParamSpec:
    """One parameter as a ground station sees it.

    ``values``: the only values allowed (an enum parameter), else any within [lo, hi]
    (integral for an integer type).
    """

    name: str
    type: int  # MAV_PARAM_TYPE
    kind: ParamKind
    default: float
    lo: float
    hi: float
    unit: str = ""
    values: frozenset[int] | None = None

    def __post_init__(self) -> None:
        if len(self.name) > PARAM_ID_LEN:
            raise ValueError(f"{self.name}: longer than {PARAM_ID_LEN} characters")
        if self.type != REAL32 and self.type not in INT_TYPES:
            raise ValueError(f"{self.name}: unknown MAV_PARAM_TYPE {self.type}")

    def accepts_type(self, type_: int) -> bool:
        """A PARAM_SET sent as MAV_PARAM_TYPE ``type_`` is one for us: our type, or any
        integer type for an integer (values travel as C-cast float32, ArduPilot's
        encoding, so the width does not change the value)."""
        return type_ == self.type or (self.type in INT_TYPES and type_ in INT_TYPES)

    def type_refusal(self, type_: int) -> str:
        got = TYPE_NAMES.get(type_, str(type_))
        return f"{self.name} is {TYPE_NAMES[self.type]}, the set was {got}"

    def check(self, value: float) -> str | None:
        """Why ``value`` is refused for this parameter, or None."""
        if not math.isfinite(value):
            return f"{self.name}: {value} is not a finite number"
        if self.type in INT_TYPES:
            if value != round(value):
                return f"{self.name} is an integer ({TYPE_NAMES[self.type]}), got {value:g}"
            lo, hi = INT_TYPES[self.type]
            if not lo <= value <= hi:
                return f"{self.name} {value:g} does not fit {TYPE_NAMES[self.type]}"
        if self.values is not None:
            if int(value) not in self.values:
                return f"{self.name} {value:g} refused: not one of its values"
            return None
        tol = 1e-6 * max(abs(self.lo), abs(self.hi), 1e-30)  # float32 precision
        if not (self.lo - tol <= value <= self.hi + tol):
            return f"{self.name} {value:g} refused: outside [{self.lo:g}, {self.hi:g}]"
        return None


class ParamTable:
    """The parameters in their fixed order (the index a ground station asks by) with
    their current values. Values of ``GAIN`` parameters change only when the loop has
    applied them (:meth:`set`, from its answer)."""

    def __init__(self, specs: tuple[ParamSpec, ...], values: dict[str, float] | None = None):
        names = [s.name for s in specs]
        if len(set(names)) != len(names):
            raise ValueError("duplicate parameter names")
        self.specs = specs
        self.index: dict[str, int] = {s.name: i for i, s in enumerate(specs)}
        self.values: list[float] = [
            float((values or {}).get(s.name, s.default)) for s in specs
        ]

    def __len__(self) -> int:
        return len(self.specs)

    def find(self, name: str) -> ParamSpec | None:
        i = self.index.get(name)
        return None if i is None else self.specs[i]

    def value(self, name: str) -> float:
        return self.values[self.index[name]]

    def set(self, name: str, value: float) -> None:
        spec = self.specs[self.index[name]]
        if spec.type in INT_TYPES:
            value = float(round(value))
        self.values[self.index[name]] = value

    def int_value(self, name: str) -> int:
        return round(self.value(name))


def gain_specs(table: GainTable) -> tuple[ParamSpec, ...]:
    """The live gains of a :class:`GainTable` as REAL32 parameters."""
    return tuple(
        ParamSpec(p.name, REAL32, ParamKind.GAIN, p.configured, p.lo, p.hi, p.unit)
        for p in table.params
    )


#: ArduSub's parameters for the joystick (JS_*), the buttons (BTNn_*) and the ids.
INT8, INT16, INT32 = 2, 4, 6


def vehicle_params(cfg: MavlinkConfig, gains: tuple[ParamSpec, ...]) -> tuple[ParamSpec, ...]:
    """Every parameter, in index order: the live gains, then the ArduSub ones a ground
    station uses with this vehicle (their defaults from ``[mavlink]``).

    * ``SYSID_THISMAV``, ``SYSID_MYGCS``: read-only (the config sets them);
    * ``ARMING_CHECK``: read-only 1 (ArduPilot's "all checks"): the service's pre-arm
      checks always apply (MAVProxy says "Arming checks disabled" without it);
    * ``JS_GAIN_DEFAULT``, ``JS_GAIN_MAX``, ``JS_GAIN_MIN``, ``JS_GAIN_STEPS``: the pilot
      gain (live, the bridge's own);
    * ``BTN0_FUNCTION`` … ``BTN15_FUNCTION`` and ``BTNn_SFUNCTION``: ArduSub's button
      functions (INT8, live: QGroundControl's joystick page writes them).
    """
    funcs = frozenset(int(b) for b in ButtonFunction)
    ro, loc = ParamKind.READ_ONLY, ParamKind.LOCAL
    out = [
        *gains,
        ParamSpec("SYSID_THISMAV", INT16, ro, cfg.source_system, 1, 255),
        ParamSpec("SYSID_MYGCS", INT16, ro, cfg.gcs_system_id, 1, 255),
        ParamSpec("ARMING_CHECK", INT32, ro, 1, 0, 2**31 - 1),
        ParamSpec("JS_GAIN_DEFAULT", REAL32, loc, cfg.pilot_gain, 0.1, 1.0),
        ParamSpec("JS_GAIN_MAX", REAL32, loc, cfg.pilot_gain_max, 0.2, 1.0),
        ParamSpec("JS_GAIN_MIN", REAL32, loc, cfg.pilot_gain_min, 0.1, 0.8),
        ParamSpec("JS_GAIN_STEPS", INT8, loc, cfg.pilot_gain_steps, 1, 10),
    ]
    for i, f in enumerate(cfg.buttons):
        out.append(ParamSpec(f"BTN{i}_FUNCTION", INT8, loc, f, 0, 127, values=funcs))
    for i, f in enumerate(cfg.shift_buttons):
        out.append(ParamSpec(f"BTN{i}_SFUNCTION", INT8, loc, f, 0, 127, values=funcs))
    return tuple(out)
