"""A frozen Problem is frozen all the way down: the tables and lists it holds cannot be
changed behind its checks, and equality and hashing see their values."""

import pickle

import numpy as np
import pytest

from frictionstage import ModelOptions, Problem
from frictionstage.drive import HarmonicDrive
from frictionstage.frozen import FrozenDict, freeze, thaw


def lugre(sigma0):
    return Problem.from_preset("thesis").with_values(
        {"model.friction": "lugre", "model.friction.sigma0": sigma0}
    )


def test_a_friction_table_cannot_be_changed_in_place():
    q = lugre(1e5)
    before = hash(q)
    with pytest.raises(TypeError):
        q.model.friction["sigma0"] = -5.0
    with pytest.raises(AttributeError):
        q.model.friction._items = {}
    assert q.model.friction["sigma0"] == 1e5
    assert hash(q) == before


def test_equality_and_hashing_see_the_table_values():
    assert lugre(1e5) == lugre(1e5)
    assert hash(lugre(1e5)) == hash(lugre(1e5))
    assert lugre(1e5) != lugre(2e5)
    assert hash(lugre(1e5).model) == hash(lugre(1e5).model)
    assert lugre(1e5).model != lugre(2e5).model


def test_the_toml_form_is_plain_and_round_trips():
    q = lugre(1e5)
    table = q.to_dict()["model"]["friction"]
    assert type(table) is dict
    assert Problem.from_toml_string(q.to_toml_string()) == q


def test_frozen_options_pickle_to_a_worker():
    model = ModelOptions(friction={"law": "lugre", "sigma0": 2e5})
    back = pickle.loads(pickle.dumps(model))
    assert back == model
    assert isinstance(back.friction, FrozenDict)


def test_freeze_and_thaw_nest():
    frozen = freeze({"a": [1, {"b": [2, 3]}], "c": np.arange(3.0)})
    assert frozen["a"] == (1, FrozenDict({"b": (2, 3)}))
    assert not frozen["c"].flags.writeable
    assert thaw(FrozenDict({"a": (1, (2,))})) == {"a": [1, [2]]}


def test_a_harmonic_drive_keeps_no_list_that_could_change():
    given = [[[10.0], [0.0], [5.0]]] * 3
    drive = HarmonicDrive(sin_amplitudes=given, frequency=[1e3, 1e3, 1e3])
    with pytest.raises(ValueError):
        drive.sin_amplitudes[0, 0, 0] = 99.0
    given[0][0][0] = 99.0  # the caller's list is not the drive's
    assert drive.to_dict()["sin_amplitudes"][0][0][0] == 10.0
    assert isinstance(drive.frequency, tuple)
