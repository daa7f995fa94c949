"""The install's shape: Ray and Optuna are the 'sweep' extra, so the core commands never import
them, and ablate / sweep without them are one line naming the extra (exit 1)."""

import os
import subprocess
import sys
import tomllib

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
        assert '".[dev,sweep]"' in f.read()  # CI's venv has what the tests need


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
