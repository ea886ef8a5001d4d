"""The compiled laws and allocation give the numbers of the implementations they replaced.

``tests/reference`` holds the numeric path as it was before the compiled step (numpy laws,
the allocator's allocating force→speed). Both get the same inputs, cycle after cycle, from
a random but physically shaped sequence (non-finite inputs, inactive DOF, dt = 0, live gain
changes and resets included); every output and every adaptive state must be the same.
"""

from __future__ import annotations

import dataclasses
import zlib
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from controller.config import CONFIG_DIR, ControllerKind, SystemConfig, load_system_config
from controller.control.laws import ControlLaw, make_control_law
from hil_sim.paper import load_paper_case
from tests.reference.laws import make_control_law as make_reference_law

PAPER = Path(CONFIG_DIR) / "paper"


def _systems() -> Iterator[tuple[str, SystemConfig]]:
    base = load_system_config()
    for kind in ControllerKind:
        ctrl = dataclasses.replace(base.controller, kind=kind)
        yield f"vehicle-{kind.value}", dataclasses.replace(base, controller=ctrl)
    for f in sorted(PAPER.glob("*.toml")):
        case = load_paper_case(f)
        yield f"paper-{f.stem}", dataclasses.replace(case.system, controller=case.controller)
    # the variants the vehicle file leaves off: adaptation on s − φ sat(s/φ), no prior,
    # no feed-forward
    r = base.controller.rafsmc
    a = base.controller.afsmc2
    p = base.controller.pid
    assert r is not None and a is not None and p is not None
    variants = {
        "rafsmc-bl": dataclasses.replace(base.controller, kind=ControllerKind.RAFSMC,
                                         rafsmc=dataclasses.replace(
                                             r, adapt_in_boundary_layer=True,
                                             dead_zone=(0.0,) * 6, nominal_model=False,
                                             disturbance_feedforward_hz=(0.0,) * 6)),
        "afsmc2-bl": dataclasses.replace(base.controller, kind=ControllerKind.AFSMC2,
                                         afsmc2=dataclasses.replace(
                                             a, adapt_in_boundary_layer=True,
                                             dead_zone=(0.0,) * 6, leakage_f=(0.0,) * 6)),
        "pid-noff": dataclasses.replace(base.controller, kind=ControllerKind.PID,
                                        pid=dataclasses.replace(p, mass_feedforward=False,
                                                                nominal_model=False)),
    }  # fmt: skip
    for name, ctrl in variants.items():
        yield name, dataclasses.replace(base, controller=ctrl)


SYSTEMS = dict(_systems())


def _inputs(seed: int, n: int) -> Iterator[tuple[float, np.ndarray, ...]]:  # type: ignore[misc]
    """(dt, η, η̇, η_d, η̇_d, η̈_d, active): slow random walks around a tracking error."""
    rng = np.random.default_rng(seed)
    eta = np.zeros(6)
    rate = np.zeros(6)
    scale = np.array([0.3, 0.3, 0.3, 0.05, 0.05, 0.3])
    for k in range(n):
        rate = 0.98 * rate + 0.02 * rng.normal(scale=scale)
        eta = eta + 0.005 * rate
        eta_d = eta + rng.normal(scale=0.2 * scale)
        eta_d_dot = rate + rng.normal(scale=0.1 * scale)
        eta_d_ddot = rng.normal(scale=0.05 * scale)
        active = rng.random(6) > 0.1 if k % 50 else np.ones(6, dtype=bool)
        dt = 0.0 if k % 97 == 0 else 0.005
        e, ed = eta.copy(), rate.copy()
        if k % 211 == 5:
            e[rng.integers(6)] = np.nan  # a NaN refused, the state untouched
        if k % 307 == 9:
            ed[rng.integers(6)] = np.inf
        if k % 401 == 7:
            e[5] += 14.0  # the yaw wrapped around twice
        yield dt, e, ed, eta_d, eta_d_dot, eta_d_ddot, active


def _state(law: ControlLaw) -> dict[str, np.ndarray]:
    out = {k: np.array(v, copy=True) for k, v in law.signals.items()}
    for name in ("theta_f", "theta_m", "sigma", "i_term", "e", "edot", "s", "tau"):
        if hasattr(law, name):
            out[name] = np.array(getattr(law, name), copy=True)
    out["input_faults"] = np.array(law.input_faults)
    return out


@pytest.mark.parametrize("name", sorted(SYSTEMS))
def test_law_kernel_equals_the_numpy_law(name: str) -> None:
    cfg = SYSTEMS[name]
    law = make_control_law(cfg.controller, cfg.vehicle)
    ref = make_reference_law(cfg.controller, cfg.vehicle)
    assert type(law).__name__ == type(ref).__name__
    tunable = [g for g, _ in law.TUNABLE]
    for k, (dt, *x) in enumerate(_inputs(zlib.crc32(name.encode()), 3000)):
        t = 0.005 * k
        tau = law.step(t, dt, *x)
        tau_ref = ref.step(t, dt, *x)
        np.testing.assert_array_equal(tau, tau_ref, err_msg=f"{name} step {k}")
        a, b = _state(law), _state(ref)
        assert a.keys() == b.keys()
        for key in a:
            np.testing.assert_array_equal(a[key], b[key], err_msg=f"{name} step {k}: {key}")
        if k == 1500:  # a live gain change (what a ground station's PARAM_SET does)
            for g in tunable:
                v = float(law.gain(g)[2]) * 1.3 + 0.01
                law.set_gain(g, 2, v)
                ref.set_gain(g, 2, v)
        if k == 2500:
            law.reset()
            ref.reset()


@pytest.mark.parametrize("kind", [k.value for k in ControllerKind])
def test_a_copied_law_steps_on_its_own_arrays(kind: str) -> None:
    """copy.deepcopy and pickle remake the views (tau, s, theta_f …) on the copy's arrays."""
    import copy
    import pickle

    cfg = SYSTEMS[f"vehicle-{kind}"]
    law = make_control_law(cfg.controller, cfg.vehicle)
    x = next(_inputs(3, 1))
    law.step(0.0, 0.005, *x[1:])
    for dup in (copy.deepcopy(law), pickle.loads(pickle.dumps(law))):
        before = law.tau.copy()
        out = dup.step(0.005, 0.005, *x[1:])
        assert out is dup.tau and dup.signals["tau_bar"] is dup.tau
        assert dup.tau.base is dup.vectors and dup.s.base is dup.vectors
        np.testing.assert_array_equal(law.tau, before)  # the original untouched
        for g, _ in dup.TUNABLE:
            assert getattr(dup, g).base is dup.gains


def test_allocation_kernels_equal_the_previous_allocator() -> None:
    """allocate, forces_to_speeds and the one-call allocate_nb against the allocator that
    converted with numpy temporaries; feasible, infeasible and non-finite wrenches, a
    thruster lost and back."""
    from controller.allocation import ThrustAllocator
    from controller.allocation.allocator import allocate_nb
    from tests.reference.allocator import ThrustAllocator as RefAllocator

    cfg = load_system_config()
    new = ThrustAllocator.from_config(cfg.vehicle, cfg.allocation)
    ref = RefAllocator.from_config(cfg.vehicle, cfg.allocation)
    one = ThrustAllocator.from_config(cfg.vehicle, cfg.allocation)
    rng = np.random.default_rng(5)
    for k in range(4000):
        if k % 1000 == 300:
            avail = np.ones(8, dtype=bool)
            avail[rng.integers(8)] = k % 2000 != 300
            for a in (new, ref, one):
                a.set_available(avail)
        tau = rng.normal(scale=[40, 40, 60, 10, 10, 10]) * (4.0 if k % 7 == 0 else 1.0)
        if k % 501 == 3:
            tau[rng.integers(6)] = np.nan
        f = new.allocate(tau).copy()
        f_ref = ref.allocate(tau).copy()
        np.testing.assert_array_equal(f, f_ref)
        np.testing.assert_array_equal(new.scales, ref.scales)
        np.testing.assert_allclose(new.achieved, ref.achieved, rtol=1e-13, atol=1e-12)
        np.testing.assert_array_equal(new.forces_to_speeds(), ref.forces_to_speeds())
        other = rng.normal(scale=20.0, size=8)
        np.testing.assert_array_equal(new.forces_to_speeds(other), ref.forces_to_speeds(other))
        allocate_nb(one._level_pinv, one.B, tau, one.work, one.available, one.scales,
                    one.achieved)
        np.testing.assert_array_equal(one.forces, f_ref)
        np.testing.assert_array_equal(one.speeds, ref.forces_to_speeds(f_ref))
        np.testing.assert_allclose(one.achieved, ref.achieved, rtol=1e-13, atol=1e-12)
