"""The launchers in deploy/ (issue 24): each renders with its variables, and every command it runs is a
real `voxevo` command with real flags, parsed by voxevo's own parser (voxevo/cli.py)."""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
import yaml

from voxevo.cli import build_parser

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy"
SBATCH = DEPLOY / "slurm" / "voxevo-worker.sbatch"
MANIFEST = DEPLOY / "kubernetes" / "workers.yaml"
DOCKERFILE = DEPLOY / "Dockerfile"
VARIABLE = re.compile(r"\$\{(\w+)\}|\$(\w+)")

# what a user exports before `envsubst < deploy/kubernetes/workers.yaml` (the file's header)
K8S_VARIABLES = {
    "VOXEVO_IMAGE": "registry.example.org/voxevo:0.1.0",
    "VOXEVO_SERVER": "http://head.example.org:8765",
    "VOXEVO_WORKERS": "8",
    "VOXEVO_WORKER_CPUS": "4",
    "VOXEVO_WORKER_MEMORY": "4Gi",
    "VOXEVO_WORKER_BATCH": "6",
}


def voxevo_args(argv: list[str]) -> argparse.Namespace:
    """Parse a launcher's command line with voxevo's own parser; fail the test on an unknown command or flag."""
    assert argv[0] == "voxevo", f"not a voxevo command: {argv}"
    try:
        args = build_parser().parse_args(argv[1:])
    except SystemExit as exc:  # argparse's error (printed on stderr, which pytest shows)
        raise AssertionError(f"voxevo's parser refuses {argv[1:]} (exit {exc.code})") from None
    assert getattr(args, "func", None), f"{argv}: no subcommand"
    return args


def envsubst(text: str, variables: dict[str, str]) -> str:
    """GNU envsubst's substitution ($VAR and ${VAR}); the real envsubst is compared below where installed."""
    return VARIABLE.sub(lambda m: variables.get(m.group(1) or m.group(2), ""), text)


def _rendered_manifest() -> list[dict]:
    return [doc for doc in yaml.safe_load_all(envsubst(MANIFEST.read_text(), K8S_VARIABLES)) if doc]


def _worker_container() -> dict:
    (deployment,) = [d for d in _rendered_manifest() if d["kind"] == "Deployment"]
    (container,) = deployment["spec"]["template"]["spec"]["containers"]
    return container


# --- Kubernetes -------------------------------------------------------------------------------------

def test_the_manifest_uses_exactly_the_variables_its_header_lists():
    text = MANIFEST.read_text()
    used = {m.group(1) or m.group(2) for m in VARIABLE.finditer(text)}
    assert used == set(K8S_VARIABLES)
    header = "\n".join(line for line in text.splitlines() if line.startswith("#"))
    assert all(f"#   {name}" in header for name in K8S_VARIABLES), "each variable is described in the header"
    rendered = envsubst(text, K8S_VARIABLES)
    assert "$" not in rendered


@pytest.mark.skipif(shutil.which("envsubst") is None, reason="GNU gettext's envsubst is not installed")
def test_the_real_envsubst_renders_the_same():
    env = {"PATH": os.environ.get("PATH", "")} | K8S_VARIABLES
    out = subprocess.run(["envsubst"], input=MANIFEST.read_text(), env=env, capture_output=True, text=True,
                         check=True).stdout
    assert out == envsubst(MANIFEST.read_text(), K8S_VARIABLES)


def test_the_deployment_renders_with_its_variables():
    (deployment,) = [d for d in _rendered_manifest() if d["kind"] == "Deployment"]
    assert deployment["apiVersion"] == "apps/v1"
    spec = deployment["spec"]
    assert spec["replicas"] == 8
    assert spec["selector"]["matchLabels"].items() <= spec["template"]["metadata"]["labels"].items()
    container = _worker_container()
    assert container["image"] == K8S_VARIABLES["VOXEVO_IMAGE"]
    env = {e["name"]: e for e in container["env"]}
    assert env["VOXEVO_SERVER"]["value"] == K8S_VARIABLES["VOXEVO_SERVER"]
    resources = container["resources"]
    assert resources["requests"] == {"cpu": "4", "memory": "4Gi"}
    assert resources["limits"]["memory"] == "4Gi"


def test_the_token_comes_from_a_secret_and_nowhere_else():
    container = _worker_container()
    token = {e["name"]: e for e in container["env"]}["VOXEVO_TOKEN"]
    assert "value" not in token
    assert token["valueFrom"]["secretKeyRef"] == {"name": "voxevo-token", "key": "token"}
    assert "--token" not in container["command"]


def test_the_worker_command_is_real_and_uses_one_process_per_requested_core():
    container = _worker_container()
    args = voxevo_args(container["command"])
    assert args.command == "worker" and not args.check_health
    assert args.processes == int(container["resources"]["requests"]["cpu"])
    assert args.batch == 6
    assert args.health_file == "/tmp/voxevo-health"


@pytest.mark.parametrize("probe", ["startupProbe", "livenessProbe"])
def test_the_probes_check_the_health_file_the_worker_writes(probe):
    container = _worker_container()
    command = container[probe]["exec"]["command"]
    args = voxevo_args(command)
    assert args.command == "worker" and args.check_health
    assert args.health_file == voxevo_args(container["command"]).health_file
    # the probe must outlast a check's start, and the worker's files must be rewritten well within it
    assert container[probe]["timeoutSeconds"] >= 5
    assert container[probe]["periodSeconds"] * container[probe]["failureThreshold"] >= args.health_max_age


def test_the_pods_run_as_the_images_user():
    (deployment,) = [d for d in _rendered_manifest() if d["kind"] == "Deployment"]
    pod = deployment["spec"]["template"]["spec"]
    user = re.search(r"^USER (\d+)$", DOCKERFILE.read_text(), re.M)
    assert user and pod["securityContext"] == {"runAsNonRoot": True, "runAsUser": int(user.group(1))}


# --- Slurm ------------------------------------------------------------------------------------------

def _fake_voxevo(tmp_path: Path) -> Path:
    """A `voxevo` on PATH that records its argv as JSON instead of running (the batch script execs it)."""
    bindir = tmp_path / "bin"
    bindir.mkdir()
    stub = bindir / "voxevo"
    stub.write_text(f"#!{sys.executable}\nimport json, sys\n"
                    f"open({str(tmp_path / 'argv.json')!r}, 'w').write(json.dumps(['voxevo'] + sys.argv[1:]))\n")
    stub.chmod(0o755)
    return bindir


def _run_sbatch(tmp_path: Path, **env: str) -> subprocess.CompletedProcess:
    bindir = _fake_voxevo(tmp_path)
    base = {"PATH": f"{bindir}:{os.environ.get('PATH', '')}", "HOME": str(tmp_path)}
    return subprocess.run(["bash", str(SBATCH)], env=base | env, capture_output=True, text=True, timeout=30)


def test_the_batch_script_runs_a_real_worker_command_from_its_environment(tmp_path):
    done = _run_sbatch(tmp_path, VOXEVO_SERVER="http://head.cluster:8765", VOXEVO_TOKEN="s3cret",
                       SLURM_CPUS_PER_TASK="8", SLURM_ARRAY_TASK_ID="3", SLURM_ARRAY_JOB_ID="1234")
    assert done.returncode == 0, done.stderr
    argv = json.loads((tmp_path / "argv.json").read_text())
    assert "s3cret" not in argv, "the token stays in the environment, off the command line"
    args = voxevo_args(argv)
    assert args.command == "worker"
    assert (args.server, args.processes, args.batch) == ("http://head.cluster:8765", 8, 4)
    assert "array task 3 of job 1234" in done.stderr


def test_the_batch_script_takes_its_overrides(tmp_path):
    done = _run_sbatch(tmp_path, VOXEVO_SERVER="http://10.0.0.1:9000", VOXEVO_TOKEN="t",
                       SLURM_CPUS_PER_TASK="8", VOXEVO_WORKER_PROCESSES="6", VOXEVO_WORKER_BATCH="16")
    assert done.returncode == 0, done.stderr
    args = voxevo_args(json.loads((tmp_path / "argv.json").read_text()))
    assert (args.server, args.processes, args.batch) == ("http://10.0.0.1:9000", 6, 16)


@pytest.mark.parametrize("missing", ["VOXEVO_SERVER", "VOXEVO_TOKEN"])
def test_the_batch_script_refuses_to_start_without_server_or_token(tmp_path, missing):
    env = {"VOXEVO_SERVER": "http://head:8765", "VOXEVO_TOKEN": "t"}
    del env[missing]
    done = _run_sbatch(tmp_path, **env)
    assert done.returncode != 0
    assert missing in done.stderr
    assert not (tmp_path / "argv.json").exists()


def test_every_sbatch_directive_comes_before_the_first_command():
    """sbatch stops reading #SBATCH lines at the first line that is not a comment or blank."""
    lines = SBATCH.read_text().splitlines()
    first_command = next(k for k, line in enumerate(lines) if line.strip() and not line.startswith("#"))
    directives = [k for k, line in enumerate(lines) if line.startswith("#SBATCH")]
    assert directives and max(directives) < first_command
    assert all(re.fullmatch(r"#SBATCH --[a-z-]+=\S+", lines[k]) for k in directives)


# --- the image --------------------------------------------------------------------------------------

def _instructions() -> list[tuple[str, str]]:
    """The Dockerfile's (INSTRUCTION, arguments), continuation lines joined, comments dropped."""
    text = re.sub(r"\\\n", " ", DOCKERFILE.read_text())
    return [(line.split(None, 1)[0].upper(), line.split(None, 1)[1]) for line in text.splitlines()
            if line.strip() and not line.lstrip().startswith("#")]


def _copied(steps: list[tuple[str, str]]) -> set[str]:
    """Every source path of the COPY instructions (all their words but the destination)."""
    return {source.rstrip("/") for kind, a in steps if kind == "COPY" for source in a.split()[:-1]}


def test_the_image_renders_its_build_argument_into_the_base():
    steps = _instructions()
    args = dict(a.split("=", 1) for kind, a in steps if kind == "ARG")
    (base,) = [a for kind, a in steps if kind == "FROM"]
    assert envsubst(base, args) == "python:3.11-slim"
    python = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["requires-python"]
    assert python == f">={args['PYTHON_VERSION']}"


def test_the_image_copies_every_package_and_installs_it_with_pip():
    steps = _instructions()
    copied = _copied(steps)
    for source in copied:
        assert (ROOT / source).exists(), f"COPY {source}: not in the repository"
    find = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]["find"]
    assert {p.rstrip("*") for p in find["include"]} <= copied
    assert "README.md" in copied  # pyproject's readme: pip cannot build without it
    assert any(kind == "RUN" and re.search(r"\bpip install \.(\s|$)", a) for kind, a in steps)


def test_the_images_default_command_is_a_real_worker():
    steps = _instructions()
    (entry,) = [json.loads(a) for kind, a in steps if kind == "ENTRYPOINT"]
    (cmd,) = [json.loads(a) for kind, a in steps if kind == "CMD"]
    assert entry == ["voxevo"]
    assert voxevo_args(entry + cmd).command == "worker"


def test_the_build_context_keeps_what_the_image_copies():
    ignore = (DEPLOY / "Dockerfile.dockerignore").read_text().splitlines()
    kept = {line[1:].rstrip("/") for line in ignore if line.startswith("!")}
    copied = _copied(_instructions())
    assert copied <= kept and "*" in ignore


# --- the guide --------------------------------------------------------------------------------------

def test_every_voxevo_command_in_the_guide_is_real():
    """docs/scale.md's shell blocks: each `voxevo ...` line parses with voxevo's parser."""
    text = (ROOT / "docs" / "scale.md").read_text()
    blocks = re.findall(r"```sh\n(.*?)```", text, re.S)
    lines = [line.split("  #")[0].strip() for block in blocks for line in block.splitlines()]
    commands = [shlex.split(re.sub(r"\$\(.*?\)", "X", line)) for line in lines if line.startswith("voxevo ")]
    assert len(commands) >= 3
    for argv in commands:
        voxevo_args(argv)
    inline = re.findall(r"`(voxevo (?:worker|serve|submit|status|best|runs)\b[^`]*)`", text)
    for line in inline:
        voxevo_args(shlex.split(line.replace("PATH", "health")))
