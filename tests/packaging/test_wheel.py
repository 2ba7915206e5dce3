"""The wheel carries everything roll needs (issue 13, part 1): build it, install it into
a fresh virtual environment, and use it from an empty directory, as a researcher who ran
``pip install roll-cli`` would.

Installing the dependencies needs the package index. Without it the test is skipped with
the reason, unless ``ROLL_REQUIRE_WHEEL=1`` (CI sets it), when it fails instead. The
development environment is never touched: the wheel is built from a copy of the sources
and installed into a new venv under the test's temporary directory.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
#: What a wheel is built from (the repository's other files do not go into it).
SOURCES = ("pyproject.toml", "README.md", "LICENSE", "roll_cli")

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]


def _env() -> dict[str, str]:
    """The environment of a user's shell: no roll settings, nothing that points Python at
    the checkout or at the development venv."""
    drop = ("ROLL_", "PYTHON", "VIRTUAL_ENV", "PIP_REQUIRE_VIRTUALENV")
    env = {k: v for k, v in os.environ.items() if not k.startswith(drop)}
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    return env


def _run(cmd: list[str], cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, cwd=cwd, env=_env(), capture_output=True, text=True, timeout=timeout, check=False)


def _need_index(tmp: Path) -> None:
    """Skip (or fail, with ROLL_REQUIRE_WHEEL=1) when the package index cannot be reached:
    the build backend is fetched as a probe."""
    res = _run([sys.executable, "-m", "pip", "download", "--no-deps", "--dest", str(tmp / "probe"),
                "setuptools>=77"], cwd=tmp, timeout=180)
    if res.returncode == 0:
        return
    why = (res.stderr.strip().splitlines() or ["pip download failed"])[-1][:300]
    if os.environ.get("ROLL_REQUIRE_WHEEL") == "1":
        pytest.fail(f"ROLL_REQUIRE_WHEEL=1 but the package index is unreachable: {why}")
    pytest.skip(f"the package index is unreachable ({why}); set ROLL_REQUIRE_WHEEL=1 to fail instead")


def _copy_sources(dest: Path) -> None:
    dest.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")
    for name in SOURCES:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, dest / name, ignore=ignore)
        else:
            shutil.copy2(src, dest / name)


def _ok(res: subprocess.CompletedProcess[str], what: str) -> str:
    assert res.returncode == 0, f"{what}: exit {res.returncode}\n--- stdout\n{res.stdout[-3000:]}\n--- stderr\n" \
                                f"{res.stderr[-3000:]}"
    return res.stdout


def test_the_wheel_installs_and_works_from_an_empty_directory(tmp_path: Path) -> None:
    t0 = time.monotonic()
    _need_index(tmp_path)
    src, dist, venv, work = tmp_path / "src", tmp_path / "dist", tmp_path / "venv", tmp_path / "work"
    _copy_sources(src)
    _ok(_run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--wheel-dir", str(dist), str(src)], cwd=tmp_path),
        "pip wheel")
    wheels = list(dist.glob("roll_cli-*.whl"))
    assert len(wheels) == 1, wheels
    import zipfile

    with zipfile.ZipFile(wheels[0]) as z:
        names = set(z.namelist())
    for shipped in ("roll_cli/data/worlds/kitchen.yaml", "roll_cli/data/robots/b21.urdf",
                    "roll_cli/data/plans/set_table.yaml", "roll_cli/data/specs/learn/navigation_time.yaml",
                    "roll_cli/data/specs/abstract/navigation.yaml", "roll_cli/__main__.py"):
        assert shipped in names, shipped
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)
    built = time.monotonic()

    base = getattr(sys, "_base_executable", sys.executable)
    _ok(_run([base, "-m", "venv", str(venv)], cwd=tmp_path), "venv")
    py, roll = venv / "bin" / "python", venv / "bin" / "roll"
    # --no-compile: byte-compiling scipy, scikit-learn and matplotlib would double the install time
    _ok(_run([str(py), "-m", "pip", "install", "--quiet", "--no-compile", str(wheels[0])], cwd=tmp_path, timeout=900),
        "pip install")
    installed = time.monotonic()

    work.mkdir()  # an empty directory: nothing of the checkout is reachable from here
    where = _ok(_run([str(py), "-c", "import roll_cli; print(roll_cli.__file__)"], cwd=work), "import")
    assert Path(where.strip()).is_relative_to(venv), where
    assert _ok(_run([str(py), "-m", "roll_cli", "--version"], cwd=work), "python -m roll_cli") == "roll 0.1.0\n"

    _ok(_run([str(roll), "init", "proj"], cwd=work), "roll init")
    assert (work / "proj" / "plans" / "random_navigation.yaml").is_file()
    out = _ok(_run([str(roll), "run", "proj/plans/random_navigation.yaml", "--args", "{n: 2}", "--store", "s.db",
                    "--world", "proj/worlds/kitchen.yaml"], cwd=work), "roll run")
    assert "stored as run 1" in out
    _ok(_run([str(roll), "world", "show", "--out", "map.png"], cwd=work), "roll world show")
    assert (work / "map.png").stat().st_size > 1000
    _ok(_run([str(roll), "spec", "validate", "proj/specs/navigation_time.yaml", "proj/plans/set_table.yaml"],
             cwd=work), "roll spec validate")
    _ok(_run([str(roll), "experiment", "figure7", "--seeds", "1", "--iterations", "2", "--switch-at", "1",
              "--artificial", "5", "--out", "f7"], cwd=work, timeout=600), "roll experiment figure7")
    for f in ("figure7.csv", "figure7.png", "report.md"):
        assert (work / "f7" / f).is_file(), f
    assert not (work / "data").exists()  # nothing used the default store
    done = time.monotonic()
    print(f"\nwheel test: build {built - t0:.0f} s, install {installed - built:.0f} s, "
          f"commands {done - installed:.0f} s, total {done - t0:.0f} s")
