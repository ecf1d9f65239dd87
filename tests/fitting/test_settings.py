"""FitSettings: one part a component, variants, checks that name the setting, JSON, and the
settings reaching the energy's terms."""

from __future__ import annotations

import json

import numpy as np
import pytest

from handviz.fitting import FitSettings
from handviz.fitting.energies import build_energy
from handviz.fitting.observation import observe
from handviz.fitting.settings import (
    CalibrationSettings,
    LeastSquaresSettings,
    ObservationSettings,
    SearchSettings,
    SwarmSettings,
)
from handviz.model.jacobians import model_data
from tests.fitting.synthetic import frame
from tests.fitting.test_energies import BASE


def test_replace_takes_a_part_or_some_of_its_fields():
    base = FitSettings()
    whole = base.replace(swarm=SwarmSettings(particles=8))
    assert whole.swarm == SwarmSettings(particles=8)
    some = base.replace(swarm={"generations": 9}, seed=3)
    assert some.swarm.generations == 9 and some.swarm.particles == base.swarm.particles
    assert some.seed == 3 and some.search == base.search
    assert base.swarm.generations != 9  # the original is unchanged (frozen)
    with pytest.raises(TypeError, match="swarm.size"):
        base.replace(swarm={"size": 8})
    with pytest.raises(TypeError, match="'particles'"):
        base.replace(particles=8)  # the parts are named, not their fields
    with pytest.raises(TypeError, match="SwarmSettings"):
        FitSettings(swarm={"particles": 8})


@pytest.mark.parametrize(
    "change, name",
    [
        ({"observation": {"max_points": -1}}, "ObservationSettings.max_points"),
        ({"observation": {"image_stride": 0}}, "ObservationSettings.image_stride"),
        ({"observation": {"min_points": 3}}, "ObservationSettings.min_points"),
        ({"collision": {"weight": -0.1}}, "CollisionSettings.weight"),
        ({"swarm": {"particles": 0}}, "SwarmSettings.particles"),
        ({"least_squares": {"lambda_min": 1.0}}, "LeastSquaresSettings.lambda_start"),
        ({"least_squares": {"lambda_up": 1.0}}, "LeastSquaresSettings.lambda_up"),
        ({"search": {"restart_flexions": (0.0, 1.5)}}, "SearchSettings.restart_flexions"),
        ({"search": {"grid_pitch": (-20.0, 70.0)}}, "SearchSettings.grid_pitch"),
        ({"calibration": {"scale_range": (1.2, 0.9)}}, "CalibrationSettings.scale_range"),
        ({"tracking": {"recent_weight": 0.0}}, "TrackingSettings.recent_weight"),
        ({"seed": -1}, "seed"),
    ],
)
def test_bad_values_name_the_setting(change, name):
    with pytest.raises(ValueError, match=name.replace(".", r"\.")):
        FitSettings().replace(**change)


def test_signed_settings_may_be_negative():
    # yaw and roll grids, and the thumb's abduction, are angles of either sign
    s = SearchSettings(grid_yaw=(-80.0, 0.0), half_closed_mcp_z_T=-10.0)
    assert s.grid_yaw == (-80.0, 0.0) and s.half_closed_mcp_z_T == -10.0


def test_as_dict_is_json_and_reads_back():
    variant = FitSettings().replace(
        swarm={"particles": 8},
        calibration=CalibrationSettings(scale_range=(0.8, 1.2)),
        least_squares=LeastSquaresSettings(tolerance=1e-3),
        observation=ObservationSettings(frame_points=900),
        data_to_model={"wrist_cut_mm": None},
    )
    text = json.dumps(variant.as_dict())
    back = FitSettings.from_dict(json.loads(text))
    assert back == variant  # lists read back as tuples
    assert json.loads(text)["swarm"]["particles"] == 8
    assert FitSettings.from_dict({"swarm": {"generations": 2}}).swarm == SwarmSettings(
        generations=2
    )


def test_the_energy_takes_its_terms_settings(model):
    pts, _, _ = frame(model, BASE)
    data = model_data(model)
    settings = FitSettings()
    obs = observe(pts, None, settings)
    names = [t.name for t in build_energy(data, obs, settings, previous=BASE).terms]
    assert names == ["data_to_model", "model_to_data", "collision", "temporal"]
    off = settings.replace(collision={"weight": 0.0}, temporal={"pose_weight": 0.0})
    off = off.replace(temporal={"velocity_weight": 0.0})
    assert [t.name for t in build_energy(data, obs, off, previous=BASE).terms] == [
        "data_to_model",
        "model_to_data",
    ]
    # the model-to-data weight scales its residuals: four times the weight, twice the residual
    moved = BASE.copy()
    moved[0] += 20.0
    r = {}
    for weight in (0.5, 2.0):
        energy = build_energy(data, obs, settings.replace(model_to_data={"weight": weight}))
        term = energy.terms[1]
        r[weight] = energy.residuals(moved[None])[:, -2 * len(term.local) :]
    assert np.abs(r[0.5]).max() > 0.01
    np.testing.assert_allclose(r[2.0], 2 * r[0.5])
    # the search has no wrist cut: its data term keeps the forearm's points
    search = build_energy(data, obs, settings, wrist_cut=False)
    assert search.terms[0].wrist_cut_mm is None
    assert build_energy(data, obs, settings).terms[0].wrist_cut_mm == 0.0
