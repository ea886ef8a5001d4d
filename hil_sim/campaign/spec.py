"""A campaign file: what to perturb, and how, across many simulated dives.

A campaign file is TOML. It names the base scenario and gives a distribution for every
quantity an episode draws (docs/campaigns.md has the format):

.. code-block:: toml

    [campaign]
    scenario = "default"        # a shipped scenario or a .toml path; --scenario overrides
    duration_s = 60.0           # each episode (default: the scenario's)

    [plant_error]               # one distribution per key of the scenario's [plant_error]
    mass_scale = { dist = "uniform", low = 0.6, high = 1.4 }
    damping_linear_scale = { dist = "uniform", low = 0.6, high = 1.4, per_element = true }

    [disturbance]               # scales the scenario's random wrench (its std), 1 = as is
    level = { dist = "uniform", low = 0.5, high = 2.0 }

    [current]                   # a constant current in the horizontal plane
    speed_mps = { dist = "uniform", low = 0.0, high = 0.3 }
    direction_deg = { dist = "uniform", low = 0.0, high = 360.0 }

    [sensor_noise]              # scales every board stream's noise
    scale = { dist = "uniform", low = 0.5, high = 2.0 }

    [start_offset]              # added to the scenario's initial pose
    x_m = { dist = "normal", mean = 0.0, std = 0.2 }

    [thruster_failure]          # one thruster's propeller gives no thrust from at_s on
    probability = 0.1
    at_s = { dist = "uniform", low = 10.0, high = 40.0 }

Distributions: ``uniform`` (``low`` < ``high``), ``normal`` (``mean``, ``std`` ≥ 0),
``choice`` (``values``, a non-empty list of numbers), ``fixed`` (``value``). A vector key
draws one value for every element unless ``per_element = true``. Everything is checked
when the file is read, before any episode runs: an unknown key, a missing or extra
parameter, an impossible distribution (``low`` ≥ ``high``, a negative ``std``, a support
outside the key's bounds, a normal whose ±6σ leaves them), each named with the file, the
key and the reason.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from controller.config import ConfigError
from controller.config.loader import load_toml

__all__ = [
    "SPECIAL_TABLES",
    "CampaignSpec",
    "Distribution",
    "Perturbation",
    "load_campaign",
    "parse_campaign",
]

#: The campaign's own tables (not scenario keys): their keys and each key's bounds.
SPECIAL_TABLES: dict[str, dict[str, tuple[float, float]]] = {
    "disturbance": {"level": (0.0, math.inf)},
    "current": {"speed_mps": (0.0, 3.0), "direction_deg": (-720.0, 720.0)},
    "sensor_noise": {"scale": (0.0, 100.0)},
    "start_offset": {
        "x_m": (-50.0, 50.0), "y_m": (-50.0, 50.0), "z_m": (-50.0, 50.0),
        "roll_rad": (-0.5, 0.5), "pitch_rad": (-0.5, 0.5), "yaw_rad": (-math.pi, math.pi),
    },
    "thruster_failure": {"at_s": (0.0, 7200.0)},
}  # fmt: skip
_DIST_PARAMS = {
    "uniform": {"low", "high"},
    "normal": {"mean", "std"},
    "choice": {"values"},
    "fixed": {"value"},
}
#: A normal distribution must keep this many standard deviations inside the key's bounds.
NORMAL_SIGMAS = 6.0


@dataclass(frozen=True)
class Distribution:
    """One distribution of a scalar (see the module docstring)."""

    kind: str
    params: tuple[tuple[str, Any], ...]

    def param(self, name: str) -> Any:
        return dict(self.params)[name]

    def support(self) -> tuple[float, float]:
        """The interval the draws fall in (a normal's: mean ± 6σ)."""
        p = dict(self.params)
        if self.kind == "uniform":
            return float(p["low"]), float(p["high"])
        if self.kind == "normal":
            return p["mean"] - NORMAL_SIGMAS * p["std"], p["mean"] + NORMAL_SIGMAS * p["std"]
        if self.kind == "choice":
            return float(min(p["values"])), float(max(p["values"]))
        return float(p["value"]), float(p["value"])

    def sample(self, rng: Any, n: int = 1) -> list[float]:
        """``n`` draws from ``rng`` (a ``numpy.random.Generator``)."""
        p = dict(self.params)
        if self.kind == "uniform":
            return [float(v) for v in rng.uniform(p["low"], p["high"], n)]
        if self.kind == "normal":
            return [float(v) for v in rng.normal(p["mean"], p["std"], n)]
        if self.kind == "choice":
            vals = p["values"]
            return [float(vals[int(i)]) for i in rng.integers(0, len(vals), n)]
        return [float(p["value"])] * n


@dataclass(frozen=True)
class Perturbation:
    """A distribution for one key: ``table.key`` (a scenario key, or a special table's)."""

    table: str
    key: str
    dist: Distribution
    length: int  # 1 for a scalar key, else the vector's length
    per_element: bool

    @property
    def name(self) -> str:
        return f"{self.table}.{self.key}"

    def columns(self) -> tuple[str, ...]:
        """The episode table's columns for this perturbation's draws."""
        if self.length == 1 or not self.per_element:
            return (self.name,)
        return tuple(f"{self.name}[{i}]" for i in range(self.length))


@dataclass(frozen=True)
class CampaignSpec:
    """A parsed campaign file."""

    source: str
    scenario: str
    duration_s: float | None
    perturbations: tuple[Perturbation, ...] = ()
    thruster_failure_probability: float = 0.0
    raw: Mapping[str, Any] = field(default_factory=dict)  # the file's tables, for the record

    def columns(self) -> tuple[str, ...]:
        cols = [c for p in self.perturbations for c in p.columns()]
        if self.thruster_failure_probability > 0.0:
            cols.append("thruster_failure.node")
        return tuple(cols)


# --------------------------------------------------------------------------- parsing


def _num(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def parse_distribution(source: str, key: str, value: Any) -> Distribution:
    """A ``{ dist = ..., ... }`` table; ConfigError naming ``key`` otherwise."""
    if _num(value):
        return Distribution("fixed", (("value", float(value)),))
    if not isinstance(value, Mapping):
        raise ConfigError(source, key, "expected a distribution table { dist = ... } or a number")
    kind = value.get("dist")
    if kind not in _DIST_PARAMS:
        raise ConfigError(source, f"{key}.dist",
                          f"must be one of {sorted(_DIST_PARAMS)} (got {kind!r})")  # fmt: skip
    want = _DIST_PARAMS[kind]
    have = set(value) - {"dist", "per_element"}
    if have - want:
        raise ConfigError(source, f"{key}.{sorted(have - want)[0]}",
                          f"unknown parameter of a {kind} distribution (it takes: "
                          f"{', '.join(sorted(want))})")  # fmt: skip
    if want - have:
        raise ConfigError(source, f"{key}.{sorted(want - have)[0]}", "missing parameter")
    params: dict[str, Any] = {}
    for name in sorted(want):
        v = value[name]
        if name == "values":
            if not isinstance(v, list) or not v or not all(_num(x) for x in v):
                raise ConfigError(source, f"{key}.values", "must be a non-empty list of numbers")
            params[name] = tuple(float(x) for x in v)
        else:
            if not _num(v):
                raise ConfigError(source, f"{key}.{name}", f"must be a finite number (got {v!r})")
            params[name] = float(v)
    if kind == "uniform" and not params["low"] < params["high"]:
        raise ConfigError(source, f"{key}.low", f"must be < high ({params['low']} ≥ "
                          f"{params['high']}): an empty interval")  # fmt: skip
    if kind == "normal" and params["std"] < 0.0:
        raise ConfigError(source, f"{key}.std", f"must be ≥ 0 (got {params['std']})")
    return Distribution(kind, tuple(params.items()))


def _check_support(source: str, key: str, dist: Distribution, lo: float, hi: float,
                   lo_open: bool, hi_open: bool) -> None:  # fmt: skip
    a, b = dist.support()
    below = a < lo or (lo_open and a <= lo)
    above = b > hi or (hi_open and b >= hi)
    if below or above:
        bound = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
        what = "±6σ of the normal" if dist.kind == "normal" else "its draws"
        raise ConfigError(source, key, f"{what} [{a:g}, {b:g}] leave the key's bounds {bound}")


def _field_bounds(f: dataclasses.Field[Any]) -> tuple[float, float, bool, bool]:
    m = f.metadata
    lo, lo_open = (m["gt"], True) if "gt" in m else (m.get("ge", -math.inf), False)
    hi, hi_open = (m["lt"], True) if "lt" in m else (m.get("le", math.inf), False)
    return float(lo), float(hi), lo_open, hi_open


def _scalar_or_vector(tp: Any) -> int | None:
    """1 for a float field, -1 for a tuple of floats, None otherwise."""
    if tp is float or tp is int:
        return 1
    if typing.get_origin(tp) is tuple:
        args = typing.get_args(tp)
        if args and args[0] in (float, int):
            return -1
    return None


def _scenario_field(section_cls: type, source: str, table: str, key: str
                    ) -> tuple[dataclasses.Field[Any], int]:  # fmt: skip
    fields = {f.name: f for f in dataclasses.fields(section_cls)}
    if key not in fields:
        known = ", ".join(sorted(fields))
        raise ConfigError(source, f"{table}.{key}", f"unknown key (this table takes: {known})")
    hints = typing.get_type_hints(section_cls)
    kind = _scalar_or_vector(hints[key])
    if kind is None:
        raise ConfigError(source, f"{table}.{key}", "not a number or a vector of numbers")
    f = fields[key]
    if kind == 1:
        return f, 1
    n = f.metadata.get("len")
    if n is None:
        default = f.default if f.default is not dataclasses.MISSING else None
        n = len(default) if isinstance(default, tuple) else None
    if n is None:
        raise ConfigError(source, f"{table}.{key}", "a vector of no fixed length")
    return f, int(n)


def parse_campaign(table: Mapping[str, Any], source: str) -> CampaignSpec:
    """Check a campaign file's tables (see the module docstring) into a CampaignSpec."""
    from hil_sim.scenario import ScenarioConfig

    known = {"campaign", "plant_error", *SPECIAL_TABLES}
    for t in table:
        if t not in known:
            raise ConfigError(source, t, f"unknown table (a campaign file takes: "
                              f"{', '.join(sorted(known))})")  # fmt: skip
    camp = table.get("campaign", {})
    if not isinstance(camp, Mapping):
        raise ConfigError(source, "campaign", "expected a table")
    for k in camp:
        if k not in ("scenario", "duration_s"):
            raise ConfigError(source, f"campaign.{k}", "unknown key (this table takes: "
                              "duration_s, scenario)")  # fmt: skip
    scenario = camp.get("scenario", "default")
    if not isinstance(scenario, str) or not scenario:
        raise ConfigError(source, "campaign.scenario", "expected a scenario name or path")
    duration = camp.get("duration_s")
    if duration is not None and not (_num(duration) and 0.0 < duration <= 7200.0):
        raise ConfigError(source, "campaign.duration_s", f"must be in (0, 7200] s (got "
                          f"{duration!r})")  # fmt: skip
    perts: list[Perturbation] = []
    pe = table.get("plant_error", {})
    if pe:
        hints = typing.get_type_hints(ScenarioConfig)
        if "plant_error" not in hints:
            raise ConfigError(source, "plant_error", "this version's scenarios have no "
                              "[plant_error] table")  # fmt: skip
        pe_cls = hints["plant_error"]
        pe_cls = next((a for a in typing.get_args(pe_cls) if a is not type(None)), pe_cls)
        for key, value in pe.items():
            f, n = _scenario_field(pe_cls, source, "plant_error", key)
            d = parse_distribution(source, f"plant_error.{key}", value)
            _check_support(source, f"plant_error.{key}", d, *_field_bounds(f))
            per = bool(value.get("per_element", False)) if isinstance(value, Mapping) else False
            perts.append(Perturbation("plant_error", key, d, n, per))
    prob = 0.0
    for t, keys in SPECIAL_TABLES.items():
        sec = table.get(t, {})
        if not isinstance(sec, Mapping):
            raise ConfigError(source, t, "expected a table")
        for key, value in sec.items():
            if t == "thruster_failure" and key == "probability":
                if not (_num(value) and 0.0 <= value <= 1.0):
                    raise ConfigError(source, "thruster_failure.probability",
                                      f"must be in [0, 1] (got {value!r})")  # fmt: skip
                prob = float(value)
                continue
            if key not in keys:
                extra = ", probability" if t == "thruster_failure" else ""
                raise ConfigError(source, f"{t}.{key}", f"unknown key (this table takes: "
                                  f"{', '.join(sorted(keys))}{extra})")  # fmt: skip
            d = parse_distribution(source, f"{t}.{key}", value)
            lo, hi = keys[key]
            _check_support(source, f"{t}.{key}", d, lo, hi, False, False)
            perts.append(Perturbation(t, key, d, 1, False))
    if table.get("thruster_failure") and prob == 0.0:
        raise ConfigError(source, "thruster_failure.probability", "missing (or 0): the table "
                          "would never act")  # fmt: skip
    return CampaignSpec(source, scenario, float(duration) if duration is not None else None,
                        tuple(perts), prob, dict(table))  # fmt: skip


def load_campaign(path: str | Path) -> CampaignSpec:
    p = Path(path)
    return parse_campaign(load_toml(p), str(p))
