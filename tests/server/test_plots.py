"""The ancestry plot labels each point with the id the API, the dashboard and its title use."""

from __future__ import annotations

from matplotlib.axes import Axes

from server.plots import ancestry_png, fitness_png


def test_ancestry_points_are_labelled_with_the_api_ids(monkeypatch):
    labels: list[str] = []
    real = Axes.annotate

    def spy(self, text, *args, **kwargs):
        labels.append(text)
        return real(self, text, *args, **kwargs)

    monkeypatch.setattr(Axes, "annotate", spy)
    lineage = [  # a second run's individuals: the stored ids are not the run-local ones
        {"id": 57, "local_id": 12, "born": 2, "fitness": 0.9, "depth": 0},
        {"id": 51, "local_id": 6, "born": 1, "fitness": 0.5, "depth": 1},
        {"id": 46, "local_id": 1, "born": 0, "fitness": None, "depth": 2},  # not evaluated: no point
    ]
    png = ancestry_png(lineage, "individual 57: fitness along its lineage")
    assert png.startswith(b"\x89PNG")
    assert labels == ["51", "57"]


def test_both_plots_name_the_fitness_unit_on_their_axis(monkeypatch):
    ylabels: list[str] = []
    real = Axes.set_ylabel

    def spy(self, text, *args, **kwargs):
        ylabels.append(text)
        return real(self, text, *args, **kwargs)

    monkeypatch.setattr(Axes, "set_ylabel", spy)
    gens = [{"generation": 0, "best": 1.0, "median": 0.5}, {"generation": 1, "best": 2.0, "median": 1.0}]
    fitness_png(gens, "run 1", "voxel lengths")
    ancestry_png([{"id": 3, "born": 0, "fitness": 1.0, "depth": 0}], "individual 3", "voxel lengths")
    fitness_png(gens)  # a caller that knows no unit: the plain word
    assert ylabels == ["fitness (voxel lengths)", "fitness (voxel lengths)", "fitness"]
