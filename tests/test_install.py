"""A plain (non-editable) install works from any directory: models, scenarios and the stand-in's overlay
are package data, read through importlib.resources, not files found next to the source tree."""

import site
import subprocess
import sys
import textwrap
import venv
from pathlib import Path

from conftest import ROOT

JOB = textwrap.dedent(
    """
    import json, pathlib, plir_twin
    from plir_twin.resources import models_dir, scenario_path, hidden_overlay
    from plir_twin.scenario import load
    from plir_twin.sim.solver import solve
    from plir_twin.sim.labstandin import hidden_params
    rec = solve(load(scenario_path("clamp.toml")))
    print(json.dumps({"package": plir_twin.__file__, "models": sorted(p.name for p in models_dir().iterdir()),
                      "charge_C": rec.charge_C, "hidden": len(hidden_params().changed()),
                      "overlay": hidden_overlay().name}))
    """
)


def test_a_non_editable_install_in_a_fresh_venv_runs_a_job_from_another_directory(tmp_path):
    wheels = tmp_path / "wheels"
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels), str(ROOT)],
                           capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert build.returncode == 0, build.stderr[-2000:]
    (wheel,) = wheels.glob("plir_twin-*.whl")
    env_dir = tmp_path / "fresh"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    py = env_dir / "bin" / "python"
    fresh_site = Path(subprocess.check_output([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], text=True).strip())
    # the fresh venv gets this one's dependencies (mujoco, numpy, ...) as a plain path entry: their .pth files,
    # this checkout's editable finder among them, are not processed there
    (fresh_site / "deps.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(fresh_site), str(wheel)],
                   check=True, capture_output=True, text=True, timeout=600)
    work = tmp_path / "elsewhere"
    work.mkdir()
    proc = subprocess.run([str(py), "-c", JOB], cwd=work, capture_output=True, text=True, timeout=600, env={"PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr[-2000:]
    import json

    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["package"].startswith(str(fresh_site)), out["package"]  # the installed copy, not this checkout
    assert {"plir.xml", "scene.xml", "README.md"} <= set(out["models"])
    assert out["charge_C"] > 0 and out["overlay"] == "hidden.toml" and out["hidden"] > 0
    cli = subprocess.run([str(py), "-m", "plir_twin", "model", "info", "--json"], cwd=work, capture_output=True, text=True, timeout=300,
                         env={"PATH": "/usr/bin:/bin"})
    assert cli.returncode == 0, cli.stderr[-2000:]
    assert json.loads(cli.stdout)["joints"]
