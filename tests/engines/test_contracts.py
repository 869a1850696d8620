"""Every catalog entry fulfils its role's contract (app/engines/base.py): it subclasses the role's
class, and each method the contract declares, or an optional capability the engine offers, takes the
contract's parameters, in order, under the same names and kinds, with a default wherever the contract
has one, and no others: what callers pass is what the contract says."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

from app.engines import base
from app.engines.catalog import ENGINES
from app.engines.load import engine_class

ENTRIES = [(role, name) for role, engines in ENGINES.items() for name in engines]
CAPABILITIES = (base.Described, base.StreamingDescriptor, base.StreamingPropagation, base.MatchVerifier)
# What the pipeline counts on for the engines that need no weights: the topology streams its descriptor
# through the decode, tracking stops decoding when the target is lost, identity verifies matches.
EXPECTED = {("descriptor", "classical"): base.StreamingDescriptor, ("tracker", "classical"): base.StreamingPropagation,
            ("tracker", "nanotrack"): base.StreamingPropagation,
            ("tracker", "sam2"): base.StreamingPropagation, ("embedder", "classical"): base.MatchVerifier}


def _params(function) -> list[inspect.Parameter]:
    return [p for p in inspect.signature(function).parameters.values() if p.name != "self"]


def signature_problems(contract, implementation) -> list[str]:
    """Why `implementation` cannot stand where `contract` is called (empty: it can)."""
    want, have = _params(contract), _params(implementation)
    problems = []
    for i, p in enumerate(want):
        if i >= len(have) or have[i].name != p.name:
            got = [q.name for q in have]
            return [f"parameters {got} do not begin with the contract's {[q.name for q in want]}"]
        if have[i].kind != p.kind:
            problems.append(f"{p.name} is {have[i].kind.description}, the contract's is {p.kind.description}")
        if p.default is not inspect.Parameter.empty and have[i].default is inspect.Parameter.empty:
            problems.append(f"{p.name} has no default; the contract's is {p.default!r}")
    extra = [q.name for q in have[len(want):]]
    if extra:
        # Callers of the contract cannot know these, and an engine that needs them has drifted from it.
        problems.append(f"{extra} are not in the contract")
    return problems


def _methods(protocol) -> list[str]:
    return [m for m in protocol.__dict__ if not m.startswith("_") and callable(protocol.__dict__[m])]


@pytest.mark.parametrize(("role", "name"), ENTRIES)
def test_catalog_entry_fulfils_its_role(role, name):
    cls = engine_class(role, name)
    contract = base.ROLES[role]
    assert issubclass(cls, contract), f"{cls.__name__} is not a {contract.__name__}"
    assert not getattr(cls, "__abstractmethods__", ()), f"{cls.__name__} leaves {cls.__abstractmethods__} abstract"
    declared = [m for m in vars(contract) if getattr(vars(contract)[m], "__isabstractmethod__", False)]
    assert declared, f"{contract.__name__} declares no method"
    problems = {m: signature_problems(getattr(contract, m), getattr(cls, m)) for m in declared}
    assert not any(problems.values()), problems
    ok, why = cls.is_available()
    assert isinstance(ok, bool) and isinstance(why, str) and why


@pytest.mark.parametrize(("role", "name"), ENTRIES)
def test_offered_capabilities_match_their_protocols(role, name):
    cls = engine_class(role, name)
    offered = [p for p in CAPABILITIES if issubclass(cls, p)]
    assert base.Described in offered  # Engine.info
    if (role, name) in EXPECTED:
        assert EXPECTED[(role, name)] in offered
    problems = {f"{p.__name__}.{m}": signature_problems(getattr(p, m), getattr(cls, m))
                for p in offered for m in _methods(p)}
    assert not any(problems.values()), problems


def test_the_check_refuses_a_drifted_signature():
    """The drift this test was written for: an embedder contract without the masks every caller passes."""

    def old_embed(self, crops): ...

    def embed(self, crops, masks=None): ...

    def needs_more(self, crops, masks=None, scale=2, *, extra): ...

    assert signature_problems(embed, old_embed)
    assert signature_problems(base.Embedder.embed, needs_more) == ["['scale', 'extra'] are not in the contract"]
    assert signature_problems(old_embed, embed) == ["['masks'] are not in the contract"]
    assert signature_problems(base.Embedder.embed, embed) == []


def test_capabilities_are_told_apart_by_isinstance():
    class Bare:
        def embed(self, crops, masks=None):
            return np.zeros((len(crops), 1), np.float32)

    class Verifying(Bare):
        def features(self, crop, mask):
            return crop

        def inliers(self, fa, fb):
            return 0

    assert base.verifier_of(Bare()) is None
    verifying = Verifying()
    assert base.verifier_of(verifying) is verifying
    assert base.describe_engine(Bare()) == {"name": "Bare"}
    assert base.describe_engine(engine_class("embedder", "classical")())["name"] == "classical-hist-lbp-sift"
