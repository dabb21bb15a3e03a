"""IdentifyOptions: one frozen set of settings, passed whole, equivalent to the keyword overrides."""

import dataclasses

import numpy as np
import pytest

import model
from identify import IdentifyOptions, identify
from model.errors import UserError
from test_identify_support import simulate_measurements


@pytest.fixture(scope="module")
def kr270():
    return model.load_robot("kr270")


def test_options_and_keyword_overrides_give_the_same_fit(kr270):
    """A fit from an options object equals the fit from the same keywords (a dropped field would differ)."""
    m, _ = simulate_measurements(kr270, np.random.default_rng(5), n_configs=20, n_stations=2)
    # px1 held at nominal: a wrong model, so no outlier search
    options = IdentifyOptions(fix=("px1",), bounds={"px2": (-0.2, 0.2)}, tracker_noise=(0.05, 0.02, 1.0),
                              outliers="off")
    by_object = identify(kr270, m, options)
    by_keywords = identify(kr270, m, fix="px1", bounds={"px2": (-0.2, 0.2)}, tracker_noise=(0.05, 0.02, 1.0),
                           outliers="off")
    assert np.array_equal(by_object.estimate, by_keywords.estimate)
    assert by_object.options == by_keywords.options == options
    assert "px1" not in by_object.names and by_object.tracker_noise == (0.05, 0.02, 1.0)
    # an override on top of options changes only that field
    refit = identify(kr270, m, options, fix=())
    assert "px1" in refit.names and refit.options.bounds == options.bounds


def test_options_are_frozen_normalised_and_checked():
    options = IdentifyOptions(known="base,tool", fix="px1")
    assert options.known == ("base", "tool") and options.fix == ("px1",)
    with pytest.raises(dataclasses.FrozenInstanceError):
        options.method = "two-step"
    with pytest.raises(TypeError, match="no setting 'fixed'"):
        options.replace(fixed=("px1",))
    with pytest.raises(UserError, match="--method 'gauss'"):
        IdentifyOptions(method="gauss")
    assert IdentifyOptions().iteration_limit == 100
    assert IdentifyOptions(max_iterations=7).iteration_limit == 7
    plain = IdentifyOptions(bounds={"px1": (-1, 1)}).as_dict()
    assert plain["bounds"] == {"px1": [-1, 1]} and plain["method"] == "joint"
