"""Both stores keep the RunStore contract: every method it names, with its parameters, so that a stage
written against the contract runs on either."""

from __future__ import annotations

import inspect

import pytest

from app.stores.base import RunStore
from app.stores.database import DatabaseStore
from app.stores.run_dir import RunDirStore


def _contract() -> dict[str, inspect.Signature]:
    return {name: inspect.signature(member) for name, member in vars(RunStore).items()
            if callable(member) and not name.startswith("_")}


def test_the_contract_names_every_layer_s_reads_and_writes():
    names = set(_contract())
    assert {"save_ingest", "save_topology", "keep_track", "save_tracks", "save_cloud", "save_identity",
            "documents"} <= names


@pytest.mark.parametrize("store", [DatabaseStore, RunDirStore])
def test_a_store_has_every_method_of_the_contract_with_its_parameters(store):
    for name, signature in _contract().items():
        member = getattr(store, name, None)
        assert callable(member), f"{store.__name__} lacks {name}"
        assert list(inspect.signature(member).parameters) == list(signature.parameters), name
