"""Workers run their batches on the GPU when asked: `voxevo worker --backend cuda`, `voxevo up --backend
cuda`, down to the evaluator's simulate_batch. The CPU stays the default. (No worker is started here:
the commands' handlers stop at the call that would start them.)"""

import pytest

from voxevo.cli import main


@pytest.fixture
def started(monkeypatch):
    """What `voxevo worker` would have started: (WorkerOptions, processes)."""
    import worker.main

    calls = []
    monkeypatch.setattr(worker.main, "run_workers", lambda options, processes: calls.append((options, processes)) or 0)
    return calls


def test_worker_backend_cuda_fills_the_device_with_one_process(started):
    assert main(["worker", "--server", "http://127.0.0.1:9", "--backend", "cuda"]) == 0
    options, processes = started[0]
    assert options.backend == "cuda" and processes == 1
    assert options.batch == 1024  # the most jobs the server hands out per claim


def test_worker_backend_cuda_keeps_explicit_sizes(started):
    assert main(["worker", "--server", "http://127.0.0.1:9", "--backend", "cuda", "--batch", "64",
                 "--processes", "2"]) == 0
    options, processes = started[0]
    assert (options.backend, options.batch, processes) == ("cuda", 64, 2)


def test_worker_defaults_to_the_cpu(started):
    assert main(["worker", "--server", "http://127.0.0.1:9", "--processes", "3"]) == 0
    options, processes = started[0]
    assert (options.backend, options.batch, processes) == ("cpu", 4, 3)


def test_unknown_backend_is_refused(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["worker", "--server", "http://127.0.0.1:9", "--backend", "tpu"])
    assert exc.value.code == 2 and "invalid choice: 'tpu'" in capsys.readouterr().err


def test_up_passes_the_backend_to_its_workers(monkeypatch):
    import voxevo.commands.up as up

    seen = {}
    monkeypatch.setattr(up, "run_up", lambda *args, **kw: seen.update(args=args, kw=kw) or 0)
    assert main(["up", "--backend", "cuda"]) == 0
    assert seen["kw"]["backend"] == "cuda" and seen["args"][3] == 1024  # batch
    assert main(["up"]) == 0
    assert seen["kw"]["backend"] == "cpu" and seen["args"][3] == 4


@pytest.mark.parametrize("backend", ["cpu", "cuda"])
def test_physics_evaluator_simulates_on_its_backend(monkeypatch, backend):
    import evolution.config
    import evolution.evaluate
    from worker.runner import choose_evaluator

    seen = {}

    def evaluate_batch(cfg, genomes, dt_scale=1.0, simulate_batch=None):
        seen["simulate_batch"] = simulate_batch
        return []

    monkeypatch.setattr(evolution.config, "stored_run_config", lambda config: config)
    monkeypatch.setattr(evolution.evaluate, "evaluate_batch", evaluate_batch)
    assert choose_evaluator(None, backend=backend)({}, [], 1.0) == []
    sim = seen["simulate_batch"]
    if backend == "cpu":
        assert sim is None  # evolution's default: engine.batch.simulate_batch on the CPU
    else:
        assert sim.keywords == {"backend": "cuda"} and sim([]) == []
