"""The compiled sim (issue 17) against the numpy it replaced (test/numpy_dynamics.py, an
independent implementation kept only here): the hull's right-hand side and integrals, the section
flow at extra stations, the derivative and whole RK4 steps (with substeps), for one vehicle and a
batch, in the compiled flows (the gyre, a uniform current, still water) and in flows evaluated in
Python (the Karman street, an accelerating current), with and without the water acting."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy_dynamics import NumpyDynamics, NumpyGyre, white_cd_v_abs_v

from ll_description.core import physics
from ll_sim.core.dynamics import DynamicsOptions, VehicleDynamics
from ll_sim.core.flow import DoubleGyre, KarmanStreet, StillWater, UniformFlow, flow_kernel, stack_flows

pytestmark = pytest.mark.core

GYRES = [DoubleGyre(0.1, 0.3, 1.0, 0.0), DoubleGyre(0.05, 0.2, 0.7, 1.3), DoubleGyre(0.3, 0.45, 1.5, 6.0)]


class _Ramp:
    """A Python-only flow: a current that grows along odom x and in time (u = a x + b t)."""

    def along(self, x, y, xd, yd, t):
        a, b = 0.2, 0.05
        x = np.asarray(x, dtype=float)
        return a * x + b * t, 0.1 + 0.0 * x, a * xd + b + 0.0 * x, 0.0 * x


def _cases():
    yield "gyre", GYRES[1], NumpyGyre(GYRES[1])
    yield "uniform", UniformFlow(0.2, -0.1), UniformFlow(0.2, -0.1)
    yield "still", StillWater(), StillWater()
    yield "karman", KarmanStreet(), KarmanStreet()
    yield "ramp", _Ramp(), _Ramp()


def _states(n: int, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    pose = np.column_stack([rng.uniform(0.2, 1.8, n), rng.uniform(0.1, 0.9, n), rng.uniform(-3, 3, n)])
    return np.column_stack([pose, rng.normal(0, 0.3, (n, 3))])


def test_the_drag_law_is_whites_at_any_speed():
    V = np.array([-1.3, -0.2, -1e-6, 0.0, 1e-6, 0.05, 0.7])
    np.testing.assert_allclose(physics.white_cd_v_abs_v(V, 0.15, 1e-6), white_cd_v_abs_v(V, 0.15, 1e-6), rtol=1e-14)
    assert physics.white_cd_v_abs_v(0.0, 0.15, 1e-6) == 0.0


def test_the_compiled_gyre_is_eq18_along_a_path():
    rng = np.random.default_rng(1)
    x, y, xd, yd = rng.normal(0, 1, (4, 11, 3))
    st = stack_flows(GYRES)
    oracle = NumpyGyre(st)
    for t in (0.0, 2.7, 31.4):
        got, want = st.along(x, y, xd, yd, t), oracle.along(x, y, xd, yd, t)
        for g, w in zip(got, want):
            np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("hydrodynamics", [True, False])
@pytest.mark.parametrize("name, flow, oracle_flow", list(_cases()), ids=[c[0] for c in _cases()])
def test_one_vehicle_is_the_numpy_model(vehicle, name, flow, oracle_flow, hydrodynamics):
    opts = DynamicsOptions(n_sections=20, hydrodynamics=hydrodynamics)
    dyn, oracle = VehicleDynamics(vehicle, flow, opts), NumpyDynamics(vehicle, oracle_flow, opts)
    assert dyn.compiled_flow == (name in ("gyre", "uniform", "still"))
    xi = np.array([-0.3, 0.0, 0.25])
    tau = np.array([2.0, -3.0, 0.7])
    for s in _states(4):
        for t in (0.0, 3.7):
            (rhs, hyd), (Vx, dWx) = dyn.state_forces(t, s, xi)
            (rhs_o, hyd_o), (Vx_o, dWx_o) = oracle.state_forces(t, s, xi)
            np.testing.assert_allclose(rhs, rhs_o, rtol=1e-12, atol=1e-13)
            np.testing.assert_allclose(hyd, hyd_o, rtol=1e-12, atol=1e-13)
            np.testing.assert_allclose(Vx, Vx_o, rtol=1e-12, atol=1e-14)
            np.testing.assert_allclose(dWx, dWx_o, rtol=1e-12, atol=1e-14)
            for got, want in zip(dyn.section_flow(t, s, xi), oracle.section_flow(t, s, xi)):
                np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)
            for got, want in zip(dyn.derivative(t, s, tau), oracle.derivative(t, s, tau)):
                np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-13)
            np.testing.assert_allclose(
                dyn.rk4_step(t, s, tau, 0.01), oracle.rk4_step(t, s, tau, 0.01), rtol=1e-13, atol=1e-15
            )
            # three substeps of h are three steps of h from t, t + h, t + 2h
            want = s
            for j in range(3):
                want = oracle.rk4_step(t + j * 0.004, want, tau, 0.004)
            np.testing.assert_allclose(dyn.rk4_step(t, s, tau, 0.004, substeps=3), want, rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("hydrodynamics", [True, False])
def test_a_batch_in_stacked_gyres_is_the_numpy_model_row_by_row(vehicle, hydrodynamics):
    opts = DynamicsOptions(n_sections=8, hydrodynamics=hydrodynamics)
    dyn = VehicleDynamics(vehicle, stack_flows(GYRES), opts)
    oracle = NumpyDynamics(vehicle, NumpyGyre(stack_flows(GYRES)), opts)
    S = _states(3, seed=9)
    tau = np.random.default_rng(2).normal(0, 5, (3, 3))
    xi = np.array([-0.4, 0.1])
    for t in (0.0, 12.5):
        (rhs, hyd), (Vx, dWx) = dyn.state_forces(t, S, xi)
        (rhs_o, hyd_o), (Vx_o, dWx_o) = oracle.state_forces(t, S, xi)
        assert rhs.shape == hyd.shape == (3, 3) and Vx.shape == dWx.shape == (2, 3)
        for got, want in ((rhs, rhs_o), (hyd, hyd_o), (Vx, Vx_o), (dWx, dWx_o)):
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-13)
        for got, want in zip(dyn.derivative(t, S, tau), oracle.derivative(t, S, tau)):
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(
            dyn.rk4_step(t, S, tau, 0.01), oracle.rk4_step(t, S, tau, 0.01), rtol=1e-13, atol=1e-15
        )


def test_a_gyres_kernel_parameters_are_its_fields_and_other_flows_have_none():
    kind, p = flow_kernel(DoubleGyre(0.2, 0.4, 0.9, 1.1))
    np.testing.assert_array_equal(p, [0.2, 0.4, 0.9, 1.1])
    kind_u, p_u = flow_kernel(UniformFlow(0.3, -0.2))
    np.testing.assert_array_equal(p_u, [0.3, -0.2, 0.0, 0.0])
    assert len({kind, kind_u, flow_kernel(KarmanStreet())[0]}) == 3
    assert flow_kernel(stack_flows(GYRES))[1].shape == (3, 4)


def test_a_long_compiled_run_stays_on_the_numpy_model(vehicle):
    """200 steps of 10 ms in the gyre with a thrust that changes every step: the two
    implementations drift apart by rounding only."""
    dyn, oracle = VehicleDynamics(vehicle, GYRES[0]), NumpyDynamics(vehicle, NumpyGyre(GYRES[0]))
    s = o = np.array([0.0, 0.0, math.pi / 2, 0.0, 0.0, 0.0])
    for k in range(200):
        tau = np.array([3.0 * math.sin(0.05 * k), 8.0 * math.cos(0.03 * k), 0.5])
        s = dyn.rk4_step(0.01 * k, s, tau, 0.01)
        o = oracle.rk4_step(0.01 * k, o, tau, 0.01)
    assert np.abs(s - o).max() < 1e-11
    assert np.abs(s[:2]).max() > 0.01  # it went somewhere


@pytest.mark.parametrize("name, flow, oracle_flow", list(_cases())[::3], ids=[c[0] for c in list(_cases())[::3]])
def test_the_sampled_port_pressures_are_the_numpy_model(vehicle, name, flow, oracle_flow):
    """The simulator's one-pass sample (forces, acceleration, eq. 17 at the 19 ports) against
    numpy, at states along a run under a thrust."""
    from numpy_dynamics import numpy_port_differentials

    from ll_sim.core.simulator import SimConfig, Simulator

    sim = Simulator(vehicle, flow, SimConfig(initial_state=(0.3, 0.2, 1.0, 0.2, -0.1, 0.3)))
    oracle = NumpyDynamics(vehicle, oracle_flow)
    sim.set_thrust(np.array([4.0, -3.0, 2.0, 1.0, 6.0]))
    for _ in range(5):
        smp = sim.sample()
        want = numpy_port_differentials(sim, oracle, sim.tau_c())
        np.testing.assert_allclose(smp.true_differential, want, rtol=1e-11, atol=1e-9)
        d = oracle.derivative(sim.t, sim.state, sim.tau_c())
        np.testing.assert_allclose(smp.nu_dot, d.nu_dot, rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(smp.true_wrench[[0, 1, 5]], d.tau_hyd, rtol=1e-12, atol=1e-12)
        sim.step()


def test_every_module_that_compiles_a_kernel_stamps_the_shared_cache():
    """A kernel inlines kernels of other files, and numba's own cache follows only the function's
    file: every module with a compiled function must be in kernels.KERNEL_MODULES (the digest of
    their sources stamps each cached function) and import kernels before it compiles."""
    import importlib.util
    import re
    from pathlib import Path

    from ll_description.core import kernels

    src = Path(__file__).resolve().parents[1] / "src"
    found = set()
    for path in [*src.glob("*/*/core/*.py"), *src.glob("*/*/*.py")]:
        text = path.read_text()
        if re.search(r"@numba\.(njit|jit|vectorize|guvectorize)", text):
            name = ".".join(path.relative_to(src / path.relative_to(src).parts[0]).with_suffix("").parts)
            found.add(name)
            assert re.search(r"^from (ll_description\.core|\.) import (\w+, )*kernels\b", text, re.M), name
    assert found and found <= set(kernels.KERNEL_MODULES), sorted(found - set(kernels.KERNEL_MODULES))
    for name in kernels.KERNEL_MODULES:  # all installed here (a vehicle without one hashes it as absent)
        assert importlib.util.find_spec(name) is not None, name
    digest = kernels.sources_digest()
    assert len(digest) == 32


def test_the_ufuncs_run_without_the_jit_as_scripts_mutation_runs_them():
    """Under NUMBA_DISABLE_JIT=1 (scripts/mutation's default) the eq. 17 and drag-law ufuncs are the
    same Python functions vectorised by numpy: the same values as compiled (numba.vectorize itself
    had failed there, and no mutant of dynamics.py could run)."""
    import json
    import os
    import subprocess
    import sys

    code = (
        "import json, numpy as np\n"
        "from ll_description.core import physics\n"
        "from ll_sim.core.hydro import dynamic_pressure, pressure_modes\n"
        "V = np.array([-0.4, -0.01, 0.0, 0.02, 0.3])\n"
        "a1, a2 = pressure_modes(V, 0.5 * V, 1025.0, 0.2, 1e-6, 3.0, 1.0)\n"
        "print(json.dumps([physics.white_cd_v_abs_v(V, 0.2, 1e-6).tolist(), a1.tolist(), a2.tolist(),\n"
        "                  dynamic_pressure(np.array([0.0, 1.0, 2.5]), 2.0, -1.5).tolist()]))\n"
        "from ll_sim.core import hydro\n"  # not numba's ufuncs, which a cache from a jitted run would hide
        "print(json.dumps([type(f).__name__ for f in (physics.white_cd_v_abs_v, hydro._a1, hydro._a2,\n"
        "                                              hydro.dynamic_pressure)]))\n"
    )

    def run(jit: bool) -> list:
        env = {k: v for k, v in os.environ.items() if k != "NUMBA_DISABLE_JIT"}
        out = subprocess.run([sys.executable, "-c", code], env=env if jit else {**env, "NUMBA_DISABLE_JIT": "1"},
                             capture_output=True, text=True)  # fmt: skip
        assert out.returncode == 0, out.stderr[-2000:]
        return [json.loads(line) for line in out.stdout.splitlines()]

    (want, compiled), (values, kinds) = run(jit=True), run(jit=False)
    assert kinds == ["vectorize"] * 4 and "vectorize" not in compiled
    for g, w in zip(values, want, strict=True):
        np.testing.assert_allclose(g, w, rtol=1e-15, atol=0)


def test_the_vehicle_stages_load_their_kernels_at_construction_not_at_the_first_samples():
    """numba loads a cached kernel at its first call (tens of ms): the cloud's module checks, the
    fusion, the law and the allocator load theirs when built, so no sample of a node's per-frame path waits for one (the
    one-call fusion kernel and the achieved wrench were loaded at the composed vehicle's second
    frame: 31 ms, three deadlines missed at every start). A fresh process, as a node's."""
    import json
    import os
    import subprocess
    import sys

    code = r"""
import array, json, sys, types
import numpy as np
from numba.core.registry import CPUDispatcher
from ll_description.core.vehicle import load_vehicle
from ll_fusion.core.fusion import LateralLineFusion
from ll_control.core.allocation import ThrusterAllocator
from ll_control.core.controllers import make_controller
from ll_control.core.supervision import Supervisor, SupervisorConfig
from ll_control.core.trajectory import SineSway
from ll_sensors.core import cloud

v = load_vehicle(sys.argv[1])
fusion = LateralLineFusion(v)
matcher = cloud.ModuleMatcher(v.module_ids, v.port_positions(), 0.002, v.sensor.full_scale)
fields = [(name, o, d, 1) for name, o, d in cloud.FIELDS]
sup = Supervisor(make_controller("rise_ll", v, 0.01), SineSway(), make_controller("rise_baseline", v, 0.01),
                 SupervisorConfig(input_sync="wrench"))
alloc = ThrusterAllocator(v.thruster_matrix(), *v.thruster_limits())

def loaded():
    return {f"{name}.{k}": len(f.signatures) for name, mod in list(sys.modules.items()) if name.startswith("ll_")
            for k, f in vars(mod).items() if isinstance(f, CPUDispatcher)}

before, rng, steps = loaded(), np.random.default_rng(1), 0
for k in range(1, 6):  # as the nodes call them: a cloud's readings and variances, odom, the wrench
    data = cloud.pack(v.port_positions(), fusion.hydrostatic + rng.normal(0, 40, fusion.n), np.full(fusion.n, 3.0),
                      v.module_ids)
    for buf in (data, array.array("B", data)):  # bytes (a take's, a view's); an rclpy message's array (LL_RAW_PUBLISH=0)
        msg = types.SimpleNamespace(data=buf, width=fusion.n, height=1, point_step=cloud.POINT_STEP,
                                    is_bigendian=False, fields=[types.SimpleNamespace(name=f[0], offset=f[1],
                                    datatype=f[2], count=1) for f in fields])
        p, var, valid, _ = matcher.read(msg)
    res = fusion.estimate(p, variance=var, attitude=(0.01, -0.02))
    sup.on_odom(k * 10**7, np.array([0.01, 0.02, 1.5]), np.zeros(3), 0.0)
    for st in sup.on_wrench(k * 10**7, np.array([res.wrench[0], res.wrench[1], res.wrench[5]])):
        alloc.solve(st.out.tau)
        steps += 1
after = loaded()
print(json.dumps([steps, sum(1 for n in before.values() if n), {k: n for k, n in after.items() if n != before[k]}]))
"""
    from conftest import REPO

    if os.environ.get("NUMBA_DISABLE_JIT", "0") != "0":  # scripts/mutation's runs: nothing is compiled
        pytest.skip("without the JIT there is no compiled kernel to load")
    out = subprocess.run(
        [sys.executable, "-c", code, str(REPO / "src/ll_description/config/cephalobot.yaml")],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    steps, n_loaded, loaded_late = json.loads(out.stdout.splitlines()[-1])
    assert steps >= 4 and n_loaded >= 5  # the path ran (a command for 4 of its 5 samples); kernels loaded
    assert loaded_late == {}  # none at the samples


def test_all_finite_is_numpys_all_isfinite_for_every_layout():
    """The per-frame finite checks (supervision, fusion_node, the cloud's is_dense): the same answer
    as np.all(np.isfinite(a)) for each special at each place, none, 2-d, strided and list inputs."""
    from ll_description.core.kernels import all_finite

    rng = np.random.default_rng(5)
    cases = [np.zeros(0), np.zeros((0, 3)), [], [1.0, 2.0], np.arange(6.0).reshape(2, 3), np.arange(12.0)[::3]]
    for n in (1, 3, 6, 18):
        for bad in (math.nan, math.inf, -math.inf, 1e308):
            for i in range(n):
                a = rng.normal(size=n)
                a[i] = bad
                cases += [a, a.reshape(1, n), a.tolist(), a[::-1]]
    for a in cases:
        assert all_finite(a) is bool(np.all(np.isfinite(a))), a
    assert sum(not all_finite(a) for a in cases) == 3 * 4 * (1 + 3 + 6 + 18)  # nan, inf and -inf; 1e308 is finite
