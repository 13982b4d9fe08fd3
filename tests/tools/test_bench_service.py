"""`voxevo bench service`: a short evolved run, then the same evaluations through the batch path.
Nothing here is timed: the test checks what the two runs must agree on (the work, every fitness)
and that the timeline it reports is one a run can have."""

import json

import pytest

from voxevo.cli import main


@pytest.fixture(scope="module")
def figures(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench-service") / "service.json"
    rc = main(["bench", "service", "--generations", "1", "--sim-time", "0.05", "--workers", "2",
               "--batch", "2", "--threads", "1", "--seed", "5", "--json", str(out)])
    return rc, json.loads(out.read_text())["service"]


def test_the_batch_path_finds_every_fitness_the_service_stored(figures):
    rc, res = figures
    assert rc == 0 and res["mismatches"] == []
    # at most 15 + 16 bodies (generations 0 and 1; identical ones share an evaluation) and as many
    # re-evaluations of new bests; this seed's run has at least 17 in all
    assert res["generations"] == 2 and 17 <= res["evaluations"] <= 31 + 31


def test_the_service_timeline_is_consistent(figures):
    _, res = figures
    gens = res["per_generation"]
    assert [g["generation"] for g in gens] == [0, 1]
    for g in gens:
        assert g["created_at"] <= g["first_start"] <= g["last_end"]
    assert gens[1]["created_at"] >= gens[0]["last_end"]  # bred only after the last result came in
    assert res["breed_s"] >= 0 and res["service_s"] > 0 and res["batch_s"] > 0
    assert res["service_rate"] == pytest.approx(res["voxel_steps"] / res["service_s"])
    assert res["ratio"] == pytest.approx(res["batch_s"] / res["service_s"])


def test_bad_options_are_refused(capsys):
    assert main(["bench", "service", "--generations", "0"]) == 2
    assert "--generations" in capsys.readouterr().err
