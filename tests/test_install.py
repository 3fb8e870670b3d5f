"""A non-editable install works from any directory: the console script, the built-in
configs (package data) and the main command, with nothing read from the source tree."""

import os
import shutil
import site
import subprocess
import sys
import sysconfig

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.slow
def test_a_non_editable_install_runs_from_another_directory(tmp_path):
    source = tmp_path / "source"  # a copy, so the build leaves nothing in the checkout
    shutil.copytree(os.path.join(ROOT, "jaxlc"), source / "jaxlc", ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(os.path.join(ROOT, name), source / name)
    venv = tmp_path / "venv"
    # Without pip: a venv's own pip and setuptools would come first on its path, and the
    # bundled setuptools may be too old to build the wheel.
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python, jaxlc = str(venv / "bin" / "python"), str(venv / "bin" / "jaxlc")
    # The dependencies, pip and setuptools come from the environment running the tests, a
    # virtual one or the system's: its site-packages, appended to the new venv's path (after the
    # venv's own, so the installed jaxlc is the one imported). --system-site-packages would
    # reach the base interpreter's instead, which inside a venv lacks them.
    ask = "import sysconfig; print(sysconfig.get_paths()['purelib'])"
    own = subprocess.run([python, "-c", ask], check=True, capture_output=True, text=True).stdout.strip()
    running = [*site.getsitepackages(), sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]]
    with open(os.path.join(own, "running_environment.pth"), "w") as f:
        f.write("\n".join(dict.fromkeys(running)) + "\n")
    # Built with the running environment's setuptools (the dev extra's): no package index needed.
    install = [python, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation", str(source)]
    built = subprocess.run(install, capture_output=True, text=True, check=False)
    assert built.returncode == 0, built.stderr[-3000:]
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}

    def run(*args):
        done = subprocess.run(args, cwd=elsewhere, env=env, capture_output=True, text=True, timeout=900, check=False)
        assert done.returncode == 0, done.stderr[-3000:]
        return done.stdout

    where = run(python, "-c", "import jaxlc; print(jaxlc.__file__)")
    assert where.startswith(str(venv)), where
    assert "train" in run(jaxlc, "--help")
    with open(os.path.join(ROOT, "jaxlc", "configs", "default.toml")) as f:
        assert run(jaxlc, "config") == f.read()  # --print-config of the default is configs/default.toml
    run(python, "-m", "jaxlc.train", "--config", "smoke", "--out", "run")
    assert (elsewhere / "run" / "eval.json").is_file() and (elsewhere / "run" / "report.md").is_file()
