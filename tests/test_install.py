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
