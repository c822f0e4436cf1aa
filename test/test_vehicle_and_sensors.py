"""The one geometry YAML, its validation, and the differential-pressure sensor model."""

import copy
import math

import numpy as np
import pytest
import yaml

from conftest import REPO
from ll_description.core.frames import J, quaternion_to_yaw, through_message, wrap_angle, yaw_to_quaternion
from ll_description.core.vehicle import VehicleConfigError, load_vehicle, vehicle_from_dict
from ll_sensors.core.sensor_model import (
    STATUS_INVALID,
    STATUS_OK,
    STATUS_SATURATED,
    DifferentialPressureSensors,
    check_readings,
)

YAML = REPO / "src" / "ll_description" / "config" / "cephalobot.yaml"


def tree():
    return yaml.safe_load(YAML.read_text())


def test_layout_of_the_letter(vehicle):
    assert vehicle.n_modules == 18
    assert vehicle.length == pytest.approx(16.0 / (1000 * math.pi * 0.075**2))  # neutral buoyancy, ~0.905 m
    stations = {}
    for x, a in zip(vehicle.module_x, np.degrees(vehicle.module_azimuth)):
        stations.setdefault(round(x, 6), []).append(round(a) % 360)
    rings = [sorted(v) for v in stations.values() if len(v) == 6]
    pairs = [sorted(v) for v in stations.values() if len(v) == 2]
    assert rings == [[0, 60, 120, 180, 240, 300]] * 2 and pairs == [[0, 180]] * 3
    ports = vehicle.port_positions()
    np.testing.assert_allclose(np.hypot(ports[:, 1], ports[:, 2]), vehicle.radius)
    assert vehicle.thruster_names == [
        "propeller",
        "vrt_bow_port",
        "vrt_bow_starboard",
        "vrt_stern_port",
        "vrt_stern_starboard",
    ]
    lo, hi = vehicle.thruster_limits()
    assert hi.max() == 10.0 and lo.min() == -10.0


@pytest.mark.parametrize(
    "path, value, message",
    [
        (("vehicle", "mass"), None, "missing value 'vehicle.mass'"),
        (("vehicle", "mass"), -16.0, "'vehicle.mass' must be > 0"),
        (("vehicle", "hull_diameter"), "wide", "'vehicle.hull_diameter' must be a number"),
        (("water", "density"), 0.0, "'water.density' must be > 0"),
        (("lateral_line", "sensor", "noise_std"), -1.0, "'lateral_line.sensor.noise_std' must be >= 0"),
        (("lateral_line", "sensor", "full_scale"), float("nan"), "must be finite"),
        (("vehicle", "added_mass", "Y_vdot"), None, "missing value 'vehicle.added_mass.Y_vdot'"),
        (("limits", "max_speed"), -2.0, "'limits.max_speed' must be > 0"),
        (("limits", "max_force"), "big", "'limits.max_force' must be a number"),
    ],
)
def test_bad_values_are_refused_by_name(path, value, message):
    t = tree()
    node = t
    for key in path[:-1]:
        node = node[key]
    if value is None:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    with pytest.raises(VehicleConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        vehicle_from_dict(t)


def test_the_input_limits_come_from_the_description_and_default_where_it_says_nothing(vehicle):
    from ll_description.core.vehicle import InputLimits

    assert vehicle.limits == InputLimits(2.0, 3.0, 0.5, 200.0, 100.0)
    t = tree()
    t["limits"] = {"max_speed": 1.0}
    assert vehicle_from_dict(t).limits == InputLimits(max_speed=1.0)
    del t["limits"]
    assert vehicle_from_dict(t).limits == InputLimits()


def test_bad_modules_and_thrusters_are_refused():
    t = tree()
    t["lateral_line"]["modules"][3] = [2.0, 0.0]
    with pytest.raises(VehicleConfigError, match="module 3 .* off the hull"):
        vehicle_from_dict(t)
    t = tree()
    t["thrusters"][1]["min"] = 20.0
    with pytest.raises(VehicleConfigError, match="vrt_bow_port.*min < max"):
        vehicle_from_dict(t)
    t = tree()
    t["thrusters"][0]["direction"] = [2.0, 0.0]
    with pytest.raises(VehicleConfigError, match="unit vector"):
        vehicle_from_dict(t)
    with pytest.raises(VehicleConfigError, match="cannot read"):
        load_vehicle("/nonexistent/cephalobot.yaml")


def test_hull_length_can_be_given(tmp_path):
    t = copy.deepcopy(tree())
    t["vehicle"]["hull_length"] = 1.0
    assert vehicle_from_dict(t).length == 1.0


def test_sensor_model_is_seeded_and_realistic(vehicle):
    spec = vehicle.sensor
    a = DifferentialPressureSensors(spec, 18, seed=3)
    b = DifferentialPressureSensors(spec, 18, seed=3)
    true = np.linspace(-500, 500, 18)
    ma, mb = a.measure(true), b.measure(true)
    np.testing.assert_array_equal(ma.readings, mb.readings)
    assert not np.array_equal(ma.readings, DifferentialPressureSensors(spec, 18, seed=4).measure(true).readings)
    # quantized to the resolution
    np.testing.assert_allclose(ma.readings / spec.resolution, np.round(ma.readings / spec.resolution), atol=1e-9)
    # noise and bias statistics
    many = np.array([a.measure(np.zeros(18)).readings for _ in range(4000)])
    assert np.std(many, axis=0).mean() == pytest.approx(
        math.sqrt(spec.noise_std**2 + spec.resolution**2 / 12), rel=0.05
    )
    np.testing.assert_allclose(many.mean(axis=0), a.bias, atol=0.1)
    assert np.all(ma.status == STATUS_OK)


def test_sensor_clips_at_full_scale(vehicle):
    s = DifferentialPressureSensors(vehicle.sensor, 18, seed=0)
    m = s.measure(np.full(18, 1e5))
    assert np.all(m.readings == vehicle.sensor.full_scale) and np.all(m.status == STATUS_SATURATED)


def test_a_noiseless_module_rounds_half_to_even_and_saturates_at_full_scale():
    """Quantisation is round-to-nearest (ties to even) on the resolution's grid, and a reading that
    reaches +-full scale after it is saturated (the compiled sensor kernel's lines)."""
    from ll_description.core.vehicle import SensorSpec

    spec = SensorSpec(full_scale=100.0, resolution=1.0, noise_std=0.0, bias_std=0.0, rate=100.0)
    s = DifferentialPressureSensors(spec, 9, seed=1)
    m = s.measure(np.array([0.4, 0.6, 1.5, 2.5, -0.6, 100.0, 99.6, -100.2, 99.4]))
    np.testing.assert_array_equal(m.readings, [0.0, 1.0, 2.0, 2.0, -1.0, 100.0, 100.0, -100.0, 99.0])
    np.testing.assert_array_equal(m.status, [STATUS_OK] * 5 + [STATUS_SATURATED] * 3 + [STATUS_OK])
    dead = DifferentialPressureSensors(spec, 3, seed=1, dead=np.array([False, True, False])).measure(np.ones(3))
    assert np.isnan(dead.readings[1]) and dead.status[1] == STATUS_INVALID and dead.readings[0] == 1.0
    with pytest.raises(ValueError, match=r"non-finite value at module index \[2\]"):
        s.measure(np.array([0.0, 0.0, np.nan, 0, 0, 0, 0, 0, 0]))


def test_bad_readings_name_the_problem():
    with pytest.raises(ValueError, match="expected 18 modules, got shape \\(17,\\)"):
        check_readings(np.zeros(17), 18)
    x = np.zeros(18)
    x[[4, 9]] = [np.nan, np.inf]
    with pytest.raises(ValueError, match=r"non-finite value at module index \[4, 9\]"):
        check_readings(x, 18)


def test_frames():
    for psi in (-3.0, -0.5, 0.0, 1.2, math.pi / 2, 3.1):
        assert quaternion_to_yaw(*yaw_to_quaternion(psi)) == pytest.approx(psi, abs=1e-15)
        assert through_message(np.array([1.0, 2.0, psi]))[2] == pytest.approx(psi, abs=1e-15)
        np.testing.assert_allclose(J(psi) @ J(psi).T, np.eye(3), atol=1e-15)
    assert wrap_angle(3 * math.pi) == pytest.approx(-math.pi)
    np.testing.assert_allclose(J(math.pi / 2) @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)  # forward = north


@pytest.mark.parametrize("rpy", [(0.0, 0.0, 0.0), (0.3, -0.2, 1.1), (-1.0, 0.7, -2.9)])
def test_a_quaternions_matrix_is_yaw_pitch_roll_and_products_compose(rpy):
    """quaternion_matrix(rpy_to_quaternion(r, p, y)) = Rz(y) Ry(p) Rx(r), written out (REP-103's
    fixed-axis roll, pitch, yaw); the matrix of a product a * b is M(a) M(b)."""
    from ll_description.core.frames import quaternion_matrix, quaternion_multiply, rpy_to_quaternion

    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    a = rpy_to_quaternion(r, p, y)
    np.testing.assert_allclose(quaternion_matrix(a), Rz @ Ry @ Rx, atol=1e-15)
    b = rpy_to_quaternion(0.4, 0.1, -0.8)
    np.testing.assert_allclose(
        quaternion_matrix(quaternion_multiply(a, b)), quaternion_matrix(a) @ quaternion_matrix(b), atol=1e-15
    )


def test_a_key_given_twice_is_refused(tmp_path):
    """YAML keeps the last of two equal keys: module 5 given twice would load 17 modules with
    module 5 moved, silently."""
    text = YAML.read_text().replace("    5: [0.35, 300.0]\n", "    5: [0.35, 300.0]\n    5: [0.30, 300.0]\n", 1)
    assert text.count("    5: [") == 2
    f = tmp_path / "dup.yaml"
    f.write_text(text)
    with pytest.raises(VehicleConfigError, match=r"duplicate key '5' at line \d+ \(first at line \d+\)"):
        load_vehicle(f)


@pytest.mark.parametrize("where, key", [("vehicle:\n", "dpeth"), ("water:\n", "salinity"), ("  sensor:\n", "gain")])
def test_an_unknown_key_is_refused(tmp_path, where, key):
    text = YAML.read_text()
    indent = "    " if where.startswith("  ") else "  "
    text = text.replace(where, f"{where}{indent}{key}: 1.0\n", 1)
    f = tmp_path / "typo.yaml"
    f.write_text(text)
    with pytest.raises(VehicleConfigError, match=f"unknown key\\(s\\) .*{key}"):
        load_vehicle(f)


@pytest.mark.parametrize("before", [0, 5, 64, 70])
@pytest.mark.parametrize("count", [1, 63, 64, 65, 200])
def test_a_runs_noise_drawn_at_once_is_the_noise_of_as_many_samples(before, count):
    """standard_noise_rows(count) (the compiled loop's) gives what count measurements would draw,
    wherever in a block it starts, and the samples after it draw as if it had been those samples."""
    one, other = (DifferentialPressureSensors(load_vehicle().sensor, 18, seed=3) for _ in range(2))
    for s in (one, other):
        for _ in range(before):
            s._standard_noise()
    drawn = np.array([one._standard_noise()[0].copy() for _ in range(count)])
    assert np.array_equal(other.standard_noise_rows(count), drawn)
    assert np.array_equal(other._standard_noise(), one._standard_noise())


def test_a_reading_is_the_true_pressure_plus_its_bias_and_its_noise_drawn_from_the_seeds_streams(vehicle):
    """Each reading is rint((true + bias + noise_std z) / q) q, bias the first stream spawned from
    the seed (normal, bias_std) and z the second's standard normals, in order; with no resolution
    (q = 0) it is not quantised at all. The variance is the spec's, one per module, read-only."""
    from dataclasses import replace

    spec = vehicle.sensor
    n = 18
    true = np.linspace(-700.0, 900.0, n)
    bias_rng, noise_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(11).spawn(2))
    bias = bias_rng.normal(0.0, spec.bias_std, n)
    z = noise_rng.standard_normal((3, n))
    for q in (spec.resolution, 0.0):
        s = DifferentialPressureSensors(replace(spec, resolution=q), n, seed=11)
        np.testing.assert_array_equal(s.bias, bias)
        for k in range(3):
            m = s.measure(true)
            x = true + bias + spec.noise_std * z[k]
            np.testing.assert_array_equal(m.readings, np.rint(x / q) * q if q else x)
            assert m.variance.shape == (n,) and not m.variance.flags.writeable
            np.testing.assert_array_equal(m.variance, np.full(n, spec.noise_std**2 + q * q / 12 + spec.bias_std**2))
    # the pinned status codes of lateral_line/pressure (docs/graph.md)
    assert (STATUS_OK, STATUS_SATURATED, STATUS_INVALID) == (0, 1, 2)


def test_a_refused_sample_draws_no_noise_and_bad_shapes_are_refused(vehicle):
    a, b = (DifferentialPressureSensors(vehicle.sensor, 18, seed=2) for _ in range(2))
    bad = np.zeros(18)
    bad[3] = np.inf
    with pytest.raises(ValueError, match=r"non-finite value at module index \[3\]"):
        a.measure(bad)
    np.testing.assert_array_equal(a.measure(np.zeros(18)).readings, b.measure(np.zeros(18)).readings)
    for shape in [(17,), (19,), (2, 9), (1, 18)]:
        with pytest.raises(ValueError, match="expected shape"):
            a.measure(np.zeros(shape))
    for wrong in [np.zeros(19), np.zeros((2, 9)), np.float64(0.0)]:
        with pytest.raises(ValueError, match="expected 18 modules"):
            check_readings(wrong, 18)
    with pytest.raises(ValueError, match="sensor specs: expected 3"):
        DifferentialPressureSensors([vehicle.sensor] * 2, 18, seed=[1, 2, 3])


def test_a_batch_of_sensors_is_each_vehicle_alone(vehicle):
    """seed a sequence: a batch, readings (N, n), vehicle i's from its own seed and spec."""
    from dataclasses import replace

    specs = [vehicle.sensor, replace(vehicle.sensor, noise_std=3.0)]
    batch = DifferentialPressureSensors(specs, 18, seed=[5, 6])
    alone = [DifferentialPressureSensors(sp, 18, seed=s) for sp, s in zip(specs, (5, 6))]
    assert not batch.single and batch.spec == specs and alone[0].single and alone[0].spec == specs[0]
    true = np.linspace(-100.0, 100.0, 18)
    m = batch.measure(np.stack([true, true]))
    assert m.readings.shape == m.variance.shape == m.status.shape == (2, 18)
    for i, s in enumerate(alone):
        one = s.measure(true)
        np.testing.assert_array_equal(m.readings[i], one.readings)
        np.testing.assert_array_equal(m.variance[i], one.variance)
