"""The bench's peers (benchmarks/peers.py) are found under the installed version's names,
and a missing peer fails the bench loudly (issue 20). No peer is installed here: fake mpe2
packages are written to disk and put first on ``sys.path``, and a missing one is a ``None``
in ``sys.modules``."""

import os
import shutil
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from benchmarks import bench_step, peers

ROOT = Path(__file__).resolve().parents[1]

#: a stand-in for mpe2's simple_spread: records what it is built with and stepped with
FAKE_SPREAD = textwrap.dedent('''
    import numpy as np
    from gymnasium import spaces

    built = []


    class _Env:
        def __init__(self, N, continuous_actions, max_cycles):
            self.kwargs = dict(N=N, continuous_actions=continuous_actions, max_cycles=max_cycles)
            self.possible_agents = [f"agent_{i}" for i in range(N)]
            self.agents = []
            self.stepped = []
            self.closed = False

        def reset(self, seed=None):
            self.agents = list(self.possible_agents)
            return {a: np.zeros(4) for a in self.agents}, {}

        def action_space(self, agent):
            return spaces.Box(0.0, 1.0, (5,), np.float32)

        def step(self, actions):  # every second step ends the episode
            self.stepped.append(actions)
            if len(self.stepped) % 2 == 0:
                self.agents = []

        def close(self):
            self.closed = True


    def parallel_env(**kwargs):
        built.append(_Env(**kwargs))
        return built[-1]
''')


@pytest.fixture
def fake_mpe2(tmp_path, monkeypatch):
    """``make(*names, broken=())``: an importable ``mpe2`` package holding the modules
    ``names`` (fake simple_spread) and ``broken`` (a module whose own import fails)."""

    def make(*names, broken=()):
        pkg = tmp_path / "site" / "mpe2"
        pkg.mkdir(parents=True)
        (pkg / "__init__.py").write_text("")
        for name in names:
            (pkg / f"{name}.py").write_text(FAKE_SPREAD)
        for name in broken:
            (pkg / f"{name}.py").write_text("import pygame_is_not_installed_here\n")
        for mod in [m for m in sys.modules if m == "mpe2" or m.startswith("mpe2.")]:
            monkeypatch.delitem(sys.modules, mod)
        monkeypatch.syspath_prepend(str(tmp_path / "site"))

    yield make
    for mod in [m for m in sys.modules if m == "mpe2" or m.startswith("mpe2.")]:
        del sys.modules[mod]


def test_mpe2_is_found_under_the_name_its_version_has(fake_mpe2):
    fake_mpe2("simple_spread_v4")  # mpe2 1.2 renamed simple_spread_v3
    module, name = peers.mpe2_spread()
    assert name == "simple_spread_v4" and module.__name__ == "mpe2.simple_spread_v4"
    assert peers.missing_peers(vmas=False) == {}
    step, close, meta = peers.mpe2_stepper(n_agents=5, seed=0)
    assert meta["name"] == "mpe2 simple_spread_v4" and meta["n_agents"] == 5
    env = module.built[-1]
    assert env.kwargs == {"N": 5, "continuous_actions": True, "max_cycles": 100_000}
    for i in range(3):
        step(i)
    assert len(env.stepped) == 3
    for actions in env.stepped:  # every agent, inside its Box
        assert sorted(actions) == sorted(env.possible_agents)
        a = np.stack(list(actions.values()))
        assert a.shape == (5, 5) and a.dtype == np.float32 and (a >= 0).all() and (a <= 1).all()
    assert meta["resets"] == 1  # the episode the second step ended
    close()
    assert env.closed


def test_mpe2_before_1_2_is_found_as_v3_and_the_newer_name_wins(fake_mpe2):
    fake_mpe2("simple_spread_v3")
    assert peers.mpe2_spread()[1] == "simple_spread_v3"
    assert peers.mpe2_stepper(3)[2]["name"] == "mpe2 simple_spread_v3"


def test_mpe2_with_both_names_uses_the_newest(fake_mpe2):
    fake_mpe2("simple_spread_v3", "simple_spread_v4")
    assert peers.mpe2_spread()[1] == peers.MPE2_SPREAD[0] == "simple_spread_v4"


@pytest.mark.parametrize("case", ["no mpe2", "no known name", "a broken module"])
def test_a_peer_that_cannot_run_is_named_with_why(fake_mpe2, monkeypatch, case):
    if case == "no mpe2":
        monkeypatch.setitem(sys.modules, "mpe2", None)
        expected = ["cannot import mpe2", "swarm_env[bench]"]
    elif case == "no known name":
        fake_mpe2("simple_spread_v2")
        expected = ["mpe2.simple_spread_v4", "mpe2.simple_spread_v3"]
    else:
        fake_mpe2(broken=["simple_spread_v4"])
        expected = ["mpe2.simple_spread_v4 does not import", "pygame_is_not_installed_here"]
    with pytest.raises(peers.PeerMissing) as exc:
        peers.mpe2_spread()
    assert isinstance(exc.value, ImportError)
    missing = peers.missing_peers(vmas=False)
    assert list(missing) == ["mpe2"]
    for text in expected:
        assert text in str(exc.value) and text in missing["mpe2"], (text, missing)
    with pytest.warns(UserWarning, match="mpe2 benchmark skipped"):
        assert peers.mpe2_stepper(3) is None


def test_vmas_is_missing_when_vmas_or_torch_does_not_import(fake_mpe2, monkeypatch):
    fake_mpe2("simple_spread_v4")
    monkeypatch.setitem(sys.modules, "vmas", None)
    missing = peers.missing_peers()
    assert list(missing) == ["vmas"] and "vmas" in missing["vmas"]
    assert peers.missing_peers(vmas=False) == {}


class _Timed(Exception):
    """Raised in place of the first measurement: the bench got past its peer check."""


def _no_timing(monkeypatch):
    def refuse():
        raise _Timed

    monkeypatch.setattr(bench_step, "bench_compile", refuse)


def test_bench_step_stops_before_timing_and_names_a_missing_peer(fake_mpe2, monkeypatch, capsys):
    _no_timing(monkeypatch)
    monkeypatch.setitem(sys.modules, "mpe2", None)
    assert bench_step.main(["--quick"]) == 1  # --quick runs no VMAS case: only mpe2 is needed
    err = capsys.readouterr().err
    assert "missing peer mpe2" in err and "--allow-missing-peers" in err and "missing peer vmas" not in err
    # the full bench also needs VMAS
    fake_mpe2("simple_spread_v4")
    monkeypatch.setitem(sys.modules, "vmas", None)
    assert bench_step.main([]) == 1
    err = capsys.readouterr().err
    assert "missing peer vmas" in err and "missing peer mpe2" not in err


def test_bench_step_goes_on_without_a_missing_peer_only_when_allowed(fake_mpe2, monkeypatch, capsys):
    _no_timing(monkeypatch)
    monkeypatch.setitem(sys.modules, "mpe2", None)
    with pytest.raises(_Timed):
        bench_step.main(["--quick", "--allow-missing-peers"])
    out = capsys.readouterr().out
    assert "not measured (--allow-missing-peers): mpe2" in out  # in the report, not only on stderr
    with pytest.raises(_Timed):  # --no-peers asks for no peer: nothing is missing
        bench_step.main(["--quick", "--no-peers"])
    # with the peer installed the report names the scenario it found
    fake_mpe2("simple_spread_v4")
    with pytest.raises(_Timed):
        bench_step.main(["--quick"])
    assert "mpe2_scenario simple_spread_v4" in capsys.readouterr().out


def test_peers_script_exits_non_zero_naming_missing_peers(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "mpe2", None)
    monkeypatch.setitem(sys.modules, "vmas", None)
    assert peers.main(["--seconds", "0.01"]) == 1
    err = capsys.readouterr().err
    assert "missing peer mpe2" in err and "missing peer vmas" in err
    with pytest.warns(UserWarning, match="skipped"):
        assert peers.main(["--seconds", "0.01", "--allow-missing-peers"]) == 0
    out = capsys.readouterr().out
    assert out.count("not measured (--allow-missing-peers)") == 2


# ------------------------------------------------------------------- make bench
def _fake_venv(tmp_path: Path, status: int) -> Path:
    """A directory to run the Makefile in, with a venv whose python prints a table, writes
    ``--json``'s file and exits with ``status``, and whose pip does nothing."""
    work = tmp_path / f"work{status}"
    (work / "venv" / "bin").mkdir(parents=True)
    (work / "pyproject.toml").write_text("")
    (work / "docs" / "results").mkdir(parents=True)
    python = work / "venv" / "bin" / "python"
    python.write_text(textwrap.dedent(f'''\
        #!/bin/sh
        while [ $# -gt 0 ]; do
            if [ "$1" = "--json" ]; then echo '{{"fake": true}}' > "$2"; fi
            shift
        done
        echo "fake bench table"
        exit {status}
        '''))
    pip = work / "venv" / "bin" / "pip"
    pip.write_text("#!/bin/sh\nexit 0\n")
    for f in (python, pip):
        f.chmod(f.stat().st_mode | stat.S_IEXEC)
    return work


def _make(work: Path, target: str) -> subprocess.CompletedProcess:
    return subprocess.run(["make", "-s", "-f", str(ROOT / "Makefile"), "-C", str(work), target, "VENV=venv"],
                          capture_output=True, text=True, timeout=60, env=dict(os.environ, MAKEFLAGS=""))


@pytest.mark.skipif(shutil.which("make") is None, reason="no make")
def test_make_bench_writes_results_and_keeps_the_benchs_exit_status(tmp_path):
    failing = _fake_venv(tmp_path, status=1)
    res = _make(failing, "bench")
    assert res.returncode != 0, res  # a bench that fails (a missing peer) fails make bench
    assert "fake bench table" in res.stdout  # the table is shown all the same
    assert (failing / "results" / "bench_step.txt").read_text() == "fake bench table\n"
    assert list((failing / "docs" / "results").iterdir()) == []  # the docs' copy is untouched
    assert _make(failing, "bench-docs").returncode != 0
    assert list((failing / "docs" / "results").iterdir()) == []
    ok = _fake_venv(tmp_path, status=0)
    res = _make(ok, "bench")
    assert res.returncode == 0, res
    assert list((ok / "docs" / "results").iterdir()) == []
    assert _make(ok, "bench-docs").returncode == 0
    for name in ("bench_step.txt", "bench_step.json"):  # the docs' copy only from bench-docs
        assert (ok / "docs" / "results" / name).read_bytes() == (ok / "results" / name).read_bytes()
