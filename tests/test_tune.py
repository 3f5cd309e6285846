"""ctr-tune: search spaces, bad input, pruning, and two real worker processes sharing one study (SQLite file
and a real PostgreSQL server) with one of them killed mid-trial."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest
import yaml
from postgres_server import postgres_server, server_bin

from ctr_policy import tune
from ctr_policy.train import apply_overrides, load_config
from ctr_policy.tune_objective import make_objective
from ctr_policy.tune_space import SEARCH_DIR, SearchSpaceError, apply_params, deep_update, load_space, parse_space
from ctr_policy.tune_storage import open_storage

# A small, fast study: A2C (8 envs) 8k steps per trial, evaluated every 2k steps on 20 targets.
TINY_SPACE = {
    "algo": "a2c",
    "objective": {"metric": "mean_error_mm", "direction": "minimize"},
    "trial": {"env": {"tolerance": {"n_steps": 6000}}},
    "params": {"algo_kwargs.learning_rate": {"low": 1.0e-4, "high": 1.0e-3, "log": True},
               "algo_kwargs.n_steps": {"choices": [8, 16]}},
}
TINY_BUDGET = ["total_timesteps=8000", "eval.freq=2000", "eval.n_targets=20", "n_envs=8"]


def _space_file(tmp_path: Path, **changes) -> Path:
    p = tmp_path / f"space_{len(list(tmp_path.glob('space_*')))}.yaml"
    p.write_text(yaml.safe_dump({**TINY_SPACE, **changes}))
    return p


def test_shipped_spaces_are_valid_and_hold_the_thesis_table_3_2_values():
    names = sorted(p.stem for p in SEARCH_DIR.glob("*.yaml"))
    assert names == ["a2c", "ddpg_her", "ppo", "ppo_budget", "ppo_local", "sac", "td3"]
    for n in names:
        load_space(n)
    # the spaces of the two studies (fixed-cost, and near the shipped config) hold the shipped ppo.yaml:
    # its baseline is a point of each
    import yaml

    shipped = yaml.safe_load((SEARCH_DIR.parent / "ppo.yaml").read_text())
    for space in ("ppo_budget", "ppo_local"):
        for p in load_space(space).params:
            node = shipped
            for part in p.key.split("."):
                node = node[part]
            assert p.contains(node), (space, p.key, node)
    # [Thesis] Table 3.2: every tuned value must be a point of our default space
    table = {"ppo": {"algo_kwargs.n_steps": 512, "algo_kwargs.batch_size": 32, "algo_kwargs.gamma": 0.9,
                     "algo_kwargs.learning_rate": 3e-4, "algo_kwargs.n_epochs": 4, "algo_kwargs.vf_coef": 0.45,
                     "policy_kwargs.net_arch": {"pi": [256, 256], "vf": [256, 256]}},
             "a2c": {"algo_kwargs.n_steps": 8, "algo_kwargs.gamma": 0.999, "algo_kwargs.learning_rate": 3e-4,
                     "algo_kwargs.gae_lambda": 0.8, "algo_kwargs.max_grad_norm": 0.7, "algo_kwargs.vf_coef": 0.87,
                     "policy_kwargs.net_arch": {"pi": [64, 64], "vf": [64, 64]}}}
    for algo, values in table.items():
        params = {p.key: p for p in load_space(algo).params}
        for key, v in values.items():
            assert params[key].contains(v), (algo, key, v)


def test_sampled_values_land_in_the_config():
    space = parse_space(TINY_SPACE)
    trial = optuna.create_study().ask()
    cfg = apply_params({"algo": "a2c", "algo_kwargs": {"gamma": 0.9}}, space.suggest(trial))
    assert 1e-4 <= cfg["algo_kwargs"]["learning_rate"] <= 1e-3 and cfg["algo_kwargs"]["n_steps"] in (8, 16)
    assert cfg["algo_kwargs"]["gamma"] == 0.9
    # PPO's minibatch is clipped to the rollout; a constant tolerance is the final one throughout
    ppo = apply_params({"algo": "ppo", "n_envs": 2, "algo_kwargs": {"n_steps": 8, "batch_size": 64},
                        "env": {"tolerance": {"kind": "linear", "initial": 0.02, "final": 0.001}}},
                       {"env.tolerance.kind": "constant"})
    assert ppo["algo_kwargs"]["batch_size"] == 16 and ppo["env"]["tolerance"]["initial"] == 0.001


@pytest.mark.parametrize("change, message", [
    ({"algo": "dqn"}, "unknown algorithm 'dqn'"),
    ({"params": {"algo_kwargs.gamma": {"low": 0.99, "high": 0.9}}}, "low (0.99) must be below high (0.9)"),
    ({"params": {"algo_kwargs.learning_rate": {"low": 0.0, "high": 1.0, "log": True}}},
     "log-scale range needs low > 0"),
    ({"params": {"policy_kwargs.net_arch": {"choices": [[64, 64]]}}}, "list choices must be scalars"),
    ({"params": {"x": {"choices": [1], "low": 0}}}, "either 'choices' or 'low'/'high'"),
    ({"objective": {"metric": "reward", "direction": "maximize"}}, "objective metric 'reward'"),
    ({"objective": {"metric": "success_rate", "direction": "up"}}, "direction 'up'"),
])
def test_invalid_spaces_are_refused_in_one_line(change, message):
    with pytest.raises(SearchSpaceError) as e:
        parse_space({**TINY_SPACE, **change}, "space.yaml")
    assert message in str(e.value) and "\n" not in str(e.value)


def _cli_error(capsys, argv: list[str]) -> str:
    rc = tune.main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1 and err.startswith("ctr-tune: error: ")
    return err


def test_bad_input_gives_one_line_and_a_non_zero_exit(tmp_path, capsys):
    db = f"sqlite:///{tmp_path / 'study.db'}"
    bad_cfg = tmp_path / "bad.yaml"
    bad_cfg.write_text(yaml.safe_dump({"algo": "dqn", "total_timesteps": 10}))
    assert "unknown algorithm 'dqn'" in _cli_error(capsys, [str(bad_cfg), "--trials", "1", "--storage", db])
    bad_space = _space_file(tmp_path, params={"algo_kwargs.gamma": {"low": 1.0, "high": 0.5}})
    assert "must be below high" in _cli_error(capsys, ["a2c", "--trials", "1", "--storage", db,
                                                       "--space", str(bad_space)])
    with __import__("socket").socket() as s:  # a loopback port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    err = _cli_error(capsys, ["a2c", "--trials", "1", "--storage", f"postgresql://u@127.0.0.1:{port}/x"])
    assert "cannot open storage postgresql://u@127.0.0.1" in err
    # a study made to maximize is not joined by a search that minimizes
    optuna.create_study(study_name="s", storage=open_storage(db), direction="maximize")
    err = _cli_error(capsys, ["a2c", "--trials", "1", "--storage", db, "--study", "s",
                              "--space", str(_space_file(tmp_path))])
    assert "created to maximize" in err and "says minimize" in err


def test_the_median_pruner_stops_a_trial_worse_than_the_median(tmp_path):
    """A real tiny training reports its evaluations; against a finished trial at 0 mm it is pruned at the first."""
    space = parse_space(TINY_SPACE)
    study = optuna.create_study(direction="minimize",
                                pruner=optuna.pruners.MedianPruner(n_startup_trials=1, n_warmup_steps=0))
    study.add_trial(optuna.create_trial(params={"algo_kwargs.learning_rate": 3e-4, "algo_kwargs.n_steps": 8},
                                        distributions=_distributions(space),
                                        value=0.0, intermediate_values={2000: 0.0, 4000: 0.0, 6000: 0.0}))
    base = apply_overrides(deep_update(load_config("a2c"), space.trial), TINY_BUDGET)
    base["total_timesteps"] = int(base["total_timesteps"])
    study.optimize(make_objective(base, space, log=lambda s: None), n_trials=1)
    t = study.trials[-1]
    assert t.state == optuna.trial.TrialState.PRUNED
    assert list(t.intermediate_values) == [2000] and t.intermediate_values[2000] > 1.0  # mm, not a success


def _distributions(space):
    trial = optuna.create_study().ask()
    space.suggest(trial)
    return trial.distributions


def _worker(url: str, study: str, space: Path, cwd: Path, log: Path, trials: int, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "ctr_policy.tune", "a2c", *TINY_BUDGET, "--trials", str(trials), "--study", study,
           "--storage", url, "--space", str(space), "--pruner", "none", "--heartbeat", "3", *extra]
    return subprocess.Popen(cmd, cwd=cwd, stdout=open(log, "w"), stderr=subprocess.STDOUT, env=dict(os.environ))


def _kill_mid_trial(url: str, tmp_path: Path) -> None:
    """Two workers share a study of 3 trials; B is killed mid-trial; A completes the study."""
    n = 3
    space = _space_file(tmp_path)
    a = _worker(url, "shared", space, tmp_path, tmp_path / "a.log", n, "--no-report")
    b = _worker(url, "shared", space, tmp_path, tmp_path / "b.log", n, "--no-report")
    killed, st = None, None
    try:
        deadline = time.monotonic() + 120
        while killed is None and time.monotonic() < deadline and b.poll() is None:
            if st is None:
                try:
                    st = optuna.load_study(study_name="shared", storage=optuna.storages.RDBStorage(
                        url, skip_table_creation=True))
                except Exception:  # tables or study not created yet (KeyError, StorageInternalError, ...)
                    time.sleep(0.2)
                    continue
            for t in st.get_trials(deepcopy=False):
                if (t.state.name == "RUNNING" and t.user_attrs.get("worker", "").endswith(f":{b.pid}")
                        and t.intermediate_values):
                    b.send_signal(signal.SIGKILL)
                    killed = t.number
                    break
            time.sleep(0.1)
        assert killed is not None, "worker B never reported mid-trial: " + (tmp_path / "b.log").read_text()[-2000:]
        assert a.wait(timeout=180) == 0, (tmp_path / "a.log").read_text()[-2000:]
    finally:
        for p in (a, b):
            if p.poll() is None:
                p.kill()
                p.wait()
    trials = optuna.load_study(study_name="shared", storage=url).get_trials(deepcopy=False)
    states = {t.number: t.state.name for t in trials}
    finished = [t for t in trials if t.state.name in ("COMPLETE", "PRUNED")]
    assert len(finished) == n, states
    assert [k for k, s in states.items() if s == "FAIL"] == [killed], states
    assert not [s for s in states.values() if s in ("RUNNING", "WAITING")], states
    retried = [t for t in finished if t.system_attrs.get("failed_trial") == killed]
    assert len(retried) == 1, states  # the killed trial ran again, once, with its parameters
    killed_trial = next(t for t in trials if t.number == killed)
    assert retried[0].params == killed_trial.params
    assert len({t.number for t in trials}) == len(trials)
    assert killed_trial.user_attrs["worker"].endswith(f":{b.pid}")
    assert any(t.user_attrs["worker"].endswith(f":{a.pid}") for t in finished)


def test_two_workers_on_the_embedded_sqlite_file_survive_a_killed_worker_and_resume(tmp_path):
    url = f"sqlite:///{tmp_path / 'optuna.db'}"
    _kill_mid_trial(url, tmp_path)
    # resume after every worker stopped: one more trial, then the report of the whole study
    out = tmp_path / "report"
    r = subprocess.run([sys.executable, "-m", "ctr_policy.tune", "a2c", *TINY_BUDGET, "--trials", "4", "--study",
                        "shared", "--storage", url, "--space", str(tmp_path / "space_0.yaml"), "--pruner", "none",
                        "--output", str(out), "--compare-targets", "20"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    trials = optuna.load_study(study_name="shared", storage=url).get_trials(deepcopy=False)
    assert sum(t.state.name == "COMPLETE" for t in trials) == 4 and len(trials) == 5
    rep = yaml.safe_load((out / "report.json").read_text())
    best = min((t for t in trials if t.state.name == "COMPLETE"), key=lambda t: t.value)
    assert rep["best"]["number"] == best.number and rep["counts"]["FAIL"] == 1
    cfg = yaml.safe_load((out / "best_config.yaml").read_text())  # a ready ctr-train config, full budget
    assert cfg["algo"] == "a2c" and cfg["total_timesteps"] == 1_000_000
    assert cfg["algo_kwargs"]["learning_rate"] == best.params["algo_kwargs.learning_rate"]
    for side in ("base", "tuned"):
        assert 0.0 <= rep["comparison"][side]["success_rate"] <= 1.0 and rep["comparison"][side]["mean_error_mm"] > 0
    for name in ("optimization_history", "param_importances", "parallel_coordinate"):
        assert (out / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "[shared] trial 4 COMPLETE" in r.stdout and "finished 4/4" in r.stdout


def test_two_workers_on_a_real_postgresql_server_survive_a_killed_worker(tmp_path):
    assert server_bin() is not None, "no PostgreSQL server binaries: the set-up installs pgserver (requirements.txt)"
    with postgres_server() as url:
        _kill_mid_trial(url, tmp_path)
