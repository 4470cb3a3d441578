"""Scenario parsing, presets and overrides."""

from __future__ import annotations

import numpy as np
import pytest

from loadid_cli.simulate.scenario import (
    EXCITATIONS,
    SCENARIO_PRESETS,
    ScenarioError,
    load_scenario,
    scenario_from_dict,
)

from .conftest import preset_dict


@pytest.mark.parametrize("name", SCENARIO_PRESETS)
def test_presets_load_with_non_aligned_sensor_frames(name):
    sc = load_scenario(name)
    assert len(sc.arms) == 2
    rel = sc.arms[1].rotation
    # the grasps face each other: the second sensor frame is not aligned with the first
    assert np.linalg.norm(rel - np.eye(3)) > 1.0
    np.testing.assert_allclose(rel @ rel.T, np.eye(3), atol=1e-12)


def test_thesis_sim_matches_the_report():
    sc = load_scenario("thesis-sim")
    assert sc.load.mass == 3.0
    np.testing.assert_array_equal(sc.load.com, [-0.5, 0.0, 0.0])
    np.testing.assert_array_equal(sc.load.inertia_com, 10.0 * np.eye(3))
    for arm in sc.arms:
        np.testing.assert_allclose(arm.noise_std**2, 0.005)
        np.testing.assert_allclose(arm.offset, 0.1)
    t = np.linspace(0.1, 4.9, 7)
    w = np.stack([s.evaluate(t, sc.motion.start)[0] for s in sc.motion.angular], axis=1)
    expected = np.stack([np.sin(2 * np.pi * t / 5), np.sin(2 * np.pi * t / 3),
                         np.sin(np.pi * t)], axis=1)
    np.testing.assert_allclose(w, expected, atol=1e-12)
    assert sc.control.rate == 1000.0


def test_thesis_experiment_is_static_then_swings():
    sc = load_scenario("thesis-experiment")
    assert sc.motion.start == 50.0
    w_before = [s.evaluate(np.array([49.9]), 50.0)[0][0] for s in sc.motion.angular]
    assert w_before == [0.0, 0.0, 0.0]
    # ω = a (2π/T) sin(2π t/T): the angle swings by ±a about its mean, a = 5° on x
    amp_x = sc.motion.angular[0].amplitude
    assert amp_x == pytest.approx(np.deg2rad(5.0) * 2 * np.pi / 8.0)
    assert sc.motion.angular[0].period == 8.0 and sc.motion.angular[1].period == 10.0
    ev = np.linalg.eigvalsh(sc.load.inertia_com)
    assert ev[0] > 0 and ev[2] <= ev[0] + ev[1]


@pytest.mark.parametrize("case", list(EXCITATIONS))
def test_excite_keeps_only_the_chosen_axes(case):
    sc = load_scenario("thesis-sim", excite=case)
    on = [s.amplitude != 0.0 for s in sc.motion.angular]
    assert tuple(on) == EXCITATIONS[case]


def test_overrides():
    sc = load_scenario("thesis-sim", duration=2.5, seed=7, estimator=False, nominal_error=0.3)
    assert (sc.duration, sc.seed, sc.control.estimator, sc.control.nominal_error) == (
        2.5, 7, False, 0.3)
    assert sc.spec["duration"] == 2.5  # the truth file records the overridden scenario


def test_unknown_preset_and_missing_file(tmp_path):
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load_scenario(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("duration = [\n")
    with pytest.raises(ScenarioError, match="bad.toml: not a valid TOML"):
        load_scenario(bad)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda r: r["load"].pop("mass"), "key load.mass: expected a number"),
        (lambda r: r["load"].update(inertia_com=[1.0, 1.0, 3.0]), "triangle inequality"),
        (lambda r: r["load"].update(inertia_com=[[1, 0, 0], [0, -1, 0], [0, 0, 1]]),
         "positive definite"),
        (lambda r: r["arms"][1].update(name="arm1"), "names must be unique"),
        (lambda r: r["arms"][0].update(position=[0.1, 0, 0]), "reference arm"),
        (lambda r: r["output"].update(rate=300.0), "output.rate: expected a divisor"),
        (lambda r: r["control"].update(model="magic"), "control.model: expected one of"),
        (lambda r: r["arm_defaults"].update(stiffness="stiff"), "arms\\[0\\].stiffness"),
        (lambda r: r.update(arms=[]), "key arms: expected 1 to 4"),
        (lambda r: r["control"].update(estimator_every=2.5), "estimator_every: expected a pos"),
        (lambda r: r["output"].update(rates={"pose": 500.0}), "output.rates.pose: expected a"),
    ],
)
def test_bad_scenarios_name_the_key(change, message):
    raw = preset_dict()
    change(raw)
    with pytest.raises(ScenarioError, match=message):
        scenario_from_dict(raw, source="s.toml")


def test_with_seed_changes_only_the_seed():
    from loadid_cli.simulate.scenario import ScenarioError, load_scenario, with_seed

    sc = load_scenario("thesis-sim", seed=2)
    other = with_seed(sc, 7)
    assert (other.seed, other.spec["seed"]) == (7, 7)
    assert (sc.seed, sc.spec["seed"]) == (2, 2)  # the original is unchanged
    assert other.spec["control"] == sc.spec["control"] and other.arms == sc.arms
    for bad in (-1, 1.5, True, "3"):
        with pytest.raises(ScenarioError, match="seed: expected a non-negative integer"):
            with_seed(sc, bad)
