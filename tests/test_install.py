"""The install's shape: Ray and Optuna are the 'sweep' extra, so the core commands never import
them, and ablate / sweep without them are one line naming the extra (exit 1); --help imports no
torch; the wheel ships the docs the help texts name; requirements.lock and setup.sh's torch build."""

import os
import subprocess
import sys
import tomllib

import pytest

ROOT = os.path.join(os.path.dirname(__file__), "..")


def test_ray_and_optuna_are_the_sweep_extra_not_core_dependencies():
    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as f:
        project = tomllib.load(f)["project"]
    core = " ".join(project["dependencies"])
    assert "ray" not in core and "optuna" not in core
    assert any(d.startswith("ray[tune]") for d in project["optional-dependencies"]["sweep"])
    from hopftrack.runinfo import TRAINED_WITH

    for name, v in TRAINED_WITH.items():  # pinned to what the shipped policies were trained with
        assert f"{name}=={v}" in project["dependencies"][[d.split("=")[0] for d in project["dependencies"]].index(name)]
    with open(os.path.join(ROOT, "scripts", "setup.sh")) as f:
        setup = f.read()
    assert 'package=".[dev,sweep]"' in setup  # with --tests (CI) the venv has what the tests need
    with open(os.path.join(ROOT, ".ci", "run")) as f:
        assert "bash scripts/setup.sh --tests && .venv/bin/python -m pytest" in f.read()


BLOCK = "import sys; sys.modules['ray'] = None; sys.modules['optuna'] = None\n"  # import ray -> ImportError


def _run(code: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.path.join(ROOT, "src"), OMP_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-c", BLOCK + code], capture_output=True, text=True, env=env, timeout=300)


def test_core_commands_work_without_ray_and_optuna(tmp_path):
    r = _run("from hopftrack.cli import main\n"
             "for argv in (['train', '--help'], ['eval', '--help'], ['export', '--help'], ['demo', '--help']):\n"
             "    assert main(argv) == 0, argv\n"
             f"assert main(['eval', '--speeds', '0.6', '--seconds', '3', '--json', {str(tmp_path / 'e.json')!r}]) == 0\n")
    assert r.returncode == 0, r.stderr[-2000:]


def test_ablate_and_sweep_without_the_extra_are_one_line(monkeypatch, cli, tmp_path):
    import hopftrack.extras as extras

    monkeypatch.setattr(extras, "find_spec", lambda name: None)
    for argv in (["ablate", "--out", tmp_path / "a"], ["sweep", "--out", tmp_path / "s"]):
        r = cli(*argv)
        assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert "hopftrack[sweep]" in r.stderr and "ray" in r.stderr
    assert not os.path.exists(tmp_path / "a") and not os.path.exists(tmp_path / "s")


def test_help_imports_neither_torch_nor_ray():
    """``hopftrack --help`` and a command's ``--help`` build the parser only: no torch, no Ray
    (torch alone costs seconds to import)."""
    r = _run("from hopftrack.cli import main\n"
             "for argv in (['--help'], ['train', '--help'], ['sweep', '--help-all'], ['ablate', '--help'],\n"
             "             ['eval', '--help'], ['demo', '--help'], ['run', '--help']):\n"
             "    assert main(argv) == 0, argv\n"
             "heavy = ('torch', 'ray', 'optuna', 'rsl_rl', 'tensordict', 'onnxruntime')\n"
             "assert not [m for m in heavy if sys.modules.get(m) is not None]\n")
    assert r.returncode == 0, r.stderr[-2000:]


def _doc_names(text: str) -> set[str]:
    """The NAMEs of the docs/NAME.md that ``text`` points to."""
    import re

    return set(re.findall(r"docs/(\w+)\.md", text)) - {"NAME"}


def _help_texts() -> str:
    """The top-level help and every command's --help-all."""
    from hopftrack import cli
    from hopftrack.cli_flags import format_help

    parser = cli.build_parser()
    commands = parser._subparsers._group_actions[0].choices
    return parser.format_help() + "".join(format_help(p, "all") for p in commands.values())


def test_every_doc_a_help_text_or_message_names_is_a_doc(cli):
    import re

    help_docs = _doc_names(_help_texts())
    assert {"sweep", "deploy", "training"} <= help_docs
    src = os.path.join(ROOT, "src", "hopftrack")
    named = set()
    for top, _, files in os.walk(src):
        for f in files:
            if f.endswith(".py"):
                with open(os.path.join(top, f)) as fh:
                    named |= _doc_names(fh.read())
    listed = cli("docs").stdout
    for name in sorted(help_docs | named):
        assert os.path.isfile(os.path.join(ROOT, "docs", name + ".md")), name
        assert re.search(rf"^{name} ", listed, re.M), name
    r = cli("docs", "docs/sweep.md")
    with open(os.path.join(ROOT, "docs", "sweep.md")) as f:
        assert r.returncode == 0 and r.stdout == f.read()


def test_docs_refuses_an_unknown_name_in_one_line(cli):
    r = cli("docs", "nope")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "sweep" in r.stderr, r.stderr
    assert r.stdout == ""


def test_the_wheel_ships_the_docs_the_help_points_to(tmp_path):
    """A wheel built from the checkout holds docs/*.md as hopftrack/docs_files/, and
    ``hopftrack docs NAME`` run from the unpacked wheel (no checkout around it) prints them."""
    import shutil
    import zipfile

    tree = tmp_path / "tree"
    tree.mkdir()
    for name in ("pyproject.toml", "setup.py", "MANIFEST.in", "README.md", "LICENSE"):
        shutil.copy(os.path.join(ROOT, name), tree / name)
    shutil.copytree(os.path.join(ROOT, "src"), tree / "src", ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    shutil.copytree(os.path.join(ROOT, "docs"), tree / "docs", ignore=shutil.ignore_patterns("data", "*.png"))
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                        "-w", str(tmp_path / "whl"), str(tree)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    (wheel,) = (tmp_path / "whl").glob("hopftrack-*.whl")
    with zipfile.ZipFile(wheel) as z:
        shipped = {n.removeprefix("hopftrack/docs_files/")[:-3] for n in z.namelist()
                   if n.startswith("hopftrack/docs_files/")}
        z.extractall(tmp_path / "site")
    assert _doc_names(_help_texts()) <= shipped
    assert shipped == {f[:-3] for f in os.listdir(os.path.join(ROOT, "docs")) if f.endswith(".md")}
    env = dict(os.environ, PYTHONPATH=str(tmp_path / "site"))
    r = subprocess.run([sys.executable, "-c", "import sys; from hopftrack.cli import main; "
                        "print(main(['docs', '--path', 'sweep']), file=sys.stderr); main(['docs', 'sweep'])"],
                       capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
    assert r.returncode == 0 and r.stderr.strip().endswith("0"), r.stderr[-2000:]
    assert r.stdout.startswith(str(tmp_path / "site" / "hopftrack" / "docs_files" / "sweep.md"))
    with open(os.path.join(ROOT, "docs", "sweep.md")) as f:
        assert r.stdout.split("\n", 1)[1] == f.read()


# ------------------------------------------------------------------ the lockfile and torch's build
def _lock() -> dict[str, str]:
    pins = {}
    with open(os.path.join(ROOT, "requirements.lock")) as f:
        for line in f:
            line = line.split("#", 1)[0].strip()
            if line:
                name, _, version = line.partition("==")
                assert version, f"requirements.lock: {line!r} is not NAME==VERSION"
                pins[name.lower().replace("_", "-")] = version
    return pins


def _requirement_name(req: str) -> str:
    import re

    return re.match(r"[A-Za-z0-9._-]+", req).group(0).lower().replace("_", "-")


def test_the_lock_pins_every_dependency_and_agrees_with_pyproject_s_pins():
    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as f:
        project = tomllib.load(f)["project"]
    lock = _lock()
    extras = project["optional-dependencies"]
    for req in project["dependencies"] + extras["dev"] + extras["sweep"] + extras["wandb"]:
        name = _requirement_name(req)
        assert name in lock, f"requirements.lock lacks {name} (run bash scripts/lock.sh)"
        if "==" in req:
            assert lock[name] == req.split("==")[1].split(";")[0].strip(), req
    assert "+" not in lock["torch"]  # torch==2.13.0: the CPU build (2.13.0+cpu) satisfies it
    assert not [n for n in lock if n.startswith("nvidia-") or n == "triton"]  # what CI tested: the CPU build


def test_setup_installs_with_the_lock_and_the_policies_torch():
    import re

    from hopftrack.runinfo import TRAINED_WITH

    with open(os.path.join(ROOT, "scripts", "setup.sh")) as f:
        setup = f.read()
    assert re.search(rf"^torch_version={re.escape(TRAINED_WITH['torch'])}$", setup, re.M)
    assert "lock=(-c requirements.lock)" in setup and setup.count('"${lock[@]}"') == 2
    assert "scripts/torch_build.py" in setup


def _torch_build():
    import importlib.util

    spec = importlib.util.spec_from_file_location("torch_build", os.path.join(ROOT, "scripts", "torch_build.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


LINUX = {"platform_system": "Linux", "sys_platform": "linux", "platform_machine": "x86_64", "python_version": "3.11"}
CUDA_DEPS = ['filelock', 'nvidia-cudnn-cu13==9.20.0.48; platform_system == "Linux"',
             'triton==3.7.0; platform_system == "Linux"', 'optree>=0.13.0; extra == "optree"']


def _report(version: str, url: str, requires: list[str], environment: dict = LINUX) -> dict:
    return {"environment": environment,
            "install": [{"metadata": {"name": "torch", "version": version, "requires_dist": requires},
                         "download_info": {"url": url}}]}


def test_torch_build_takes_a_cpu_wheel_as_it_is_and_the_cpu_index_for_a_cuda_one():
    tb = _torch_build()
    local = _report("2.13.0+cpu", "file:///opt/wheels/torch-2.13.0%2Bcpu-cp311-cp311-manylinux_2_28_x86_64.whl",
                    ["filelock", "sympy>=1.13.3"])
    args, why = tb.decide(local, "2.13.0")
    assert args == ["torch==2.13.0"] and "torch-2.13.0+cpu-cp311" in why and "CPU build" in why
    pypi = _report("2.13.0", "https://example.invalid/torch-2.13.0-cp311-cp311-manylinux_2_28_x86_64.whl", CUDA_DEPS)
    args, why = tb.decide(pypi, "2.13.0")
    assert args == ["torch==2.13.0+cpu", "--extra-index-url", tb.CPU_INDEX] and "CUDA build" in why
    mac = dict(LINUX, platform_system="Darwin", sys_platform="darwin", platform_machine="arm64")
    args, why = tb.decide(_report("2.13.0", "https://example.invalid/torch-2.13.0-cp311-none-macosx_11_0_arm64.whl",
                                  CUDA_DEPS, mac), "2.13.0")
    assert args == ["torch==2.13.0"] and "no CUDA dependencies" in why  # the markers say Linux only
    args, _ = tb.decide(_report("2.13.0+cu130", "https://example.invalid/torch-2.13.0%2Bcu130-cp311.whl", []), "2.13.0")
    assert args[0] == "torch==2.13.0+cpu"
    with pytest.raises(ValueError, match="installs no torch"):
        tb.decide({"install": []}, "2.13.0")


def test_torch_build_cli(tmp_path, capsys):
    import json

    tb = _torch_build()
    report = tmp_path / "r.json"
    report.write_text(json.dumps(_report("2.13.0", "https://example.invalid/torch-2.13.0-cp311.whl", CUDA_DEPS)))
    assert tb.main(["--report", str(report), "2.13.0"]) == 0
    out, err = capsys.readouterr()
    assert out.split() == ["torch==2.13.0+cpu", "--extra-index-url", tb.CPU_INDEX] and err.startswith("torch_build: ")
    assert tb.main(["--dry-run", "--report", str(report), "2.13.0"]) == 0
    assert capsys.readouterr().out.startswith("pip install torch==2.13.0+cpu --extra-index-url ")
    for bad in ([], ["2.13.0+cpu"], ["--report"], ["-x"], ["1", "2"]):
        assert tb.main(bad) == 2, bad
        assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert tb.main(["--report", str(tmp_path / "missing.json"), "2.13.0"]) == 1


@pytest.mark.slow
def test_torch_build_asks_pip_here(tmp_path):
    """The real question to this machine's pip (its configuration: here a local +cpu wheel) and
    to PyPI alone (no configuration: on Linux x86_64 a CUDA build, so the CPU index). Metadata
    only; skipped where PyPI cannot be reached."""
    import platform

    script = os.path.join(ROOT, "scripts", "torch_build.py")
    r = subprocess.run([sys.executable, script, "2.13.0"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split()[0] in ("torch==2.13.0", "torch==2.13.0+cpu") and "torch_build: pip" in r.stderr
    env = {k: v for k, v in os.environ.items() if not k.startswith("PIP_")}
    env["PIP_CONFIG_FILE"] = os.devnull  # PyPI alone: no find-links, no mirrors, no constraints
    r = subprocess.run([sys.executable, script, "2.13.0"], capture_output=True, text=True, timeout=600, env=env)
    if r.returncode == 1 and "could not resolve" in r.stderr:
        pytest.skip(f"PyPI not reachable: {r.stderr.strip()}")
    assert r.returncode == 0, r.stderr
    if platform.system() == "Linux" and platform.machine() == "x86_64":
        assert r.stdout.split()[0] == "torch==2.13.0+cpu" and "CUDA build" in r.stderr, r.stderr
