"""ukgen.sim.gencache: ukgen simulate's per-user cache of generated controller files (issue 19 item 6).

A second run of the same spec takes the files from the cache (the generator is not called) and simulates
the same bytes; the key follows the spec's bytes, its file name and ukgen's sources; entries are private
(0600 in a 0700 folder), unsafe ones are refused like compiled libraries, tampered ones are ignored.
"""
from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import ukgen
from ukgen.codegen.runtime import CacheError
from ukgen.sim import gencache
from ukgen.sim.simulation import generated_controller

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "specs" / "formation_well_posed.yaml"


@pytest.fixture()
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.delenv("UKGEN_NO_GENERATED_CACHE", raising=False)
    return tmp_path / "xdg" / "ukgen" / "generated"


def _entries(folder: Path) -> list[Path]:
    return sorted(folder.glob("*.json")) if folder.exists() else []


def test_second_run_comes_from_the_cache_with_the_same_controller(cache, monkeypatch):
    system = ukgen.load(SPEC)
    first = generated_controller(system.spec, "numpy", system=system)
    [entry] = _entries(cache)
    assert stat.S_IMODE(entry.stat().st_mode) == 0o600 and stat.S_IMODE(cache.stat().st_mode) == 0o700
    reference = ukgen.load(SPEC).compile("numpy")  # System's own path: no cache
    monkeypatch.setattr(ukgen.System, "generate", lambda *a, **k: pytest.fail("generated again"))
    monkeypatch.setattr("ukgen.codegen.build.generate_files", lambda *a, **k: pytest.fail("generated again"))
    second = generated_controller(ukgen.load(SPEC).spec, "numpy")
    q0 = np.array(system.spec.simulation.q0, dtype=float)
    args = (0.3, q0, np.zeros_like(q0) + 0.1, reference.default_alpha())
    for ctrl in (first, second):
        for a, b in zip(ctrl.control(*args), reference.control(*args)):
            assert np.array_equal(np.asarray(a), np.asarray(b))


def test_the_key_follows_the_spec_bytes_its_name_and_the_sources(monkeypatch):
    spec = ukgen.load(SPEC).spec
    k = gencache.key(spec, ("c",))
    assert gencache.key(spec, ("numpy",)) != k
    other = ukgen.System.from_text(spec.text + "\n# a comment\n", SPEC.name).spec
    assert gencache.key(other, ("c",)) != k  # other bytes (the header holds the spec's sha256)
    renamed = ukgen.System.from_text(spec.text, "renamed.yaml").spec
    assert gencache.key(renamed, ("c",)) != k  # the header names the file
    same = ukgen.System.from_text(spec.text, str(Path("/elsewhere") / SPEC.name)).spec
    assert gencache.key(same, ("c",)) == k  # only the base name is in the generated files
    monkeypatch.setattr(gencache, "_SOURCE_HASH", "0" * 64)
    assert gencache.key(spec, ("c",)) != k


def test_unsafe_entries_are_refused_and_tampered_ones_ignored(cache):
    system = ukgen.load(SPEC)
    generated_controller(system.spec, "numpy", system=system)
    [entry] = _entries(cache)
    os.chmod(entry, 0o666)
    with pytest.raises(CacheError, match="writable by group and others"):
        generated_controller(system.spec, "numpy", system=system)
    os.chmod(entry, 0o600)
    entry.write_text('{"key": "not this one", "files": {}}', encoding="utf-8")
    ctrl = generated_controller(system.spec, "numpy", system=system)  # ignored: generated and stored again
    assert ctrl.NQ == system.spec.n
    assert '"not this one"' not in entry.read_text(encoding="utf-8")


def test_the_cache_can_be_turned_off(cache, monkeypatch):
    monkeypatch.setenv("UKGEN_NO_GENERATED_CACHE", "1")
    system = ukgen.load(SPEC)
    generated_controller(system.spec, "numpy", system=system)
    assert not cache.exists()


def test_simulate_from_the_cache_writes_the_same_trajectory(tmp_path):
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "xdg")}
    env.pop("UKGEN_NO_GENERATED_CACHE", None)
    outs = []
    for run in ("miss", "hit"):
        out = tmp_path / run
        subprocess.run([sys.executable, "-m", "ukgen", "simulate", str(SPEC), "--t-final", "0.2", "--no-plots",
                        "--out", str(out)], check=True, env=env, cwd=tmp_path, capture_output=True,
                       stdin=subprocess.DEVNULL)
        outs.append(out)
        assert len(_entries(tmp_path / "xdg" / "ukgen" / "generated")) == 1
        summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
        assert summary["generated_files_from_cache"] is (run == "hit")
    for name in ("trajectory.csv", "trajectory_without_constraints.csv"):
        assert (outs[0] / name).read_bytes() == (outs[1] / name).read_bytes(), name


def test_eviction_removes_the_least_recently_used_old_entries(cache, monkeypatch):
    monkeypatch.setattr(gencache, "MAX_ENTRIES", 3)
    system = ukgen.load(SPEC)
    generated_controller(system.spec, "numpy", system=system)
    [fresh] = _entries(cache)
    old = [cache / f"{c * 64}.json" for c in "abc"]
    for i, p in enumerate(old):  # unused for years, a the least recently
        p.write_text("{}", encoding="utf-8")
        os.chmod(p, 0o600)
        os.utime(p, (1e9 + i, 1e9 + i))
    gencache.store("d" * 64, {"x.py": ""})  # 5 entries, 3 kept: a and b go, c stays, the fresh ones stay
    assert {p.name for p in _entries(cache)} == {fresh.name, f"{'c' * 64}.json", f"{'d' * 64}.json"}
