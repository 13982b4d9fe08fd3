"""The server's evolution interface: the real package and the test double provide the same Protocol.

Each method of server.evo.Evolution must exist on both implementations with the same parameters
(names, kinds, defaults) and the same return annotation up to the config type, so a drifting
signature fails here rather than in a service test that only the double runs.
"""

from __future__ import annotations

import inspect

import pytest

from evolution.config import ConfigError, RunConfig
from evolution.loop import Breeding
from evolution.population import Evaluated, Individual
from server import noop_evolution
from server.evo import REAL, Evolution, EvolutionUnavailable, RealEvolution, load_evolution

IMPLEMENTATIONS = {"real": REAL, "double": noop_evolution.EVOLUTION}
# Parameters whose annotation names the implementation's own config type (RunConfig, NoopConfig).
CONFIG_PARAMETERS = {"cfg"}


def _protocol_methods() -> list[str]:
    return sorted(
        name for name, value in vars(Evolution).items() if inspect.isfunction(value) and not name.startswith("_")
    )


def _shape(func: object) -> tuple[list[tuple[str, object, object, object]], object]:
    """(parameters as (name, kind, default, annotation), return annotation) of a bound method."""
    sig = inspect.signature(func)  # type: ignore[arg-type]
    params = [
        (p.name, p.kind, p.default, None if p.name in CONFIG_PARAMETERS else p.annotation)
        for p in sig.parameters.values()
    ]
    return params, sig.return_annotation


def test_the_protocol_has_the_methods_the_server_calls():
    assert _protocol_methods() == [
        "build_scene", "decode", "initial_population", "load_run_config", "next_generation",
    ]


@pytest.mark.parametrize("which", sorted(IMPLEMENTATIONS))
def test_each_implementation_provides_the_protocol_signature_by_signature(which):
    impl = IMPLEMENTATIONS[which]
    assert isinstance(impl, Evolution)
    for name in _protocol_methods():
        want_params, want_return = _shape(getattr(Evolution, name).__get__(impl))
        got_params, got_return = _shape(getattr(impl, name))
        assert got_params == want_params, f"{which}.{name}: parameters differ from server.evo.Evolution"
        if name == "load_run_config":  # returns the implementation's own config type
            continue
        if name == "build_scene" and which == "double":
            assert got_return == "None", f"{which}.{name}"  # a narrower return: the double has no scenes
            continue
        assert got_return == want_return, f"{which}.{name}: return annotation differs"


def test_a_drifted_signature_is_caught():
    """The check above fails for an implementation whose method gained or renamed a parameter."""

    class Drifted(RealEvolution):
        def next_generation(self, cfg, generation, candidates, first_id):  # renamed next_id
            return super().next_generation(cfg, generation, candidates, first_id)

    want, _ = _shape(Evolution.next_generation.__get__(REAL))
    got, _ = _shape(Drifted().next_generation)
    assert got != want

    class Missing:
        def load_run_config(self, source):
            return source

    assert not isinstance(Missing(), Evolution)


@pytest.mark.parametrize("which", sorted(IMPLEMENTATIONS))
def test_both_breed_with_evolutions_own_types(which):
    evo = IMPLEMENTATIONS[which]
    small = {"population": 3, "generations": 1}
    if which == "real":
        small |= {"newcomers": 1, "grid": {"x": 4, "y": 4, "z": 3}}
    cfg = evo.load_run_config(small)
    first = evo.initial_population(cfg)
    assert [type(i) for i in first] == [Individual] * 3 and all(i.phenotype_key for i in first)
    evaluated = [Evaluated(ind, "ok", float(ind.id)) for ind in first]
    bred = evo.next_generation(cfg, 0, evaluated, len(first))
    assert isinstance(bred, Breeding) and all(isinstance(c, Individual) and c.phenotype_key for c in bred.children)
    with pytest.raises(ConfigError, match="population"):
        evo.load_run_config({"population": 0})


def test_the_real_phenotype_key_is_the_decoded_bodys():
    """Breeding's key is what decoding the genome gives: the server need not decode to find clones."""
    cfg = REAL.load_run_config({"population": 3, "newcomers": 1, "grid": {"x": 4, "y": 4, "z": 3}})
    assert isinstance(cfg, RunConfig)
    first = REAL.initial_population(cfg)
    bred = REAL.next_generation(cfg, 0, [Evaluated(i, "ok", float(i.id)) for i in first], len(first))
    for ind in [*first, *bred.children]:
        body = REAL.decode(cfg, ind.genome)
        assert body is not None and body.key() == ind.phenotype_key


def test_load_evolution_picks_the_package_or_a_module_with_evolution():
    assert load_evolution() is REAL and load_evolution("evolution") is REAL
    assert load_evolution("server.noop_evolution") is noop_evolution.EVOLUTION
    with pytest.raises(EvolutionUnavailable, match="EVOLUTION"):
        load_evolution("server.settings")  # importable, but no EVOLUTION
    with pytest.raises(EvolutionUnavailable, match="cannot import"):
        load_evolution("server.no_such_module")


def test_the_server_never_decodes_while_it_breeds(tmp_path, monkeypatch):
    """Phenotype keys come from breeding: creating a run and breeding its next generation with the real
    package calls server.evo's decode zero times (the worker's evaluation is the one decode)."""
    import server.evo
    from evolution.result import EvalResult
    from evolution.status import EvalStatus
    from server.orchestrator import Orchestrator
    from server.settings import ServerSettings
    from server.store import Store

    calls = []
    real_decode = server.evo.decode
    monkeypatch.setattr(server.evo, "decode", lambda *a: calls.append(a) or real_decode(*a))
    orch = Orchestrator(ServerSettings(db=tmp_path / "d.sqlite"), REAL)
    store = Store.open(tmp_path / "d.sqlite")
    config = {"population": 3, "newcomers": 1, "generations": 1, "reevaluate_best": False,
              "grid": {"x": 4, "y": 4, "z": 3}}
    run_id = orch.create_run(store, orch.validate(config))
    token, jobs = store.claim("w", 10, lease_s=60)
    done = [store.complete(j.job.id, "w", token, EvalResult(EvalStatus.OK, 1.0 + j.local_id)) for j in jobs]
    orch.after_reports(store, done)
    assert store.get_run(run_id).generation == 1 and calls == []
    cfg = orch.config_of(store, run_id)
    for cand in store.candidates(run_id, 1):
        ind = cand.individual
        assert ind.phenotype_key == real_decode(cfg, ind.genome).key()
