"""`ctr-train CONFIG.yaml [key=value ...]`: train a policy on the batched CTR reach environment.

The output folder holds model.zip, the observation/reward normalisation (vecnormalize.pkl and
normalization.json), the exact config (config.yaml) and robot description (robot.yaml) used,
metrics.json (periodic targeting evaluations), TensorBoard logs (tb/) and checkpoints/.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .algorithms import ALGOS, algorithm
from .normalisation import ObsNormalisation

CONFIG_DIR = Path(__file__).parent / "configs"


def load_config(path: str | Path) -> dict[str, Any]:
    """Read a YAML config; a bare name (e.g. 'ppo') means the shipped configs/<name>.yaml."""
    p = Path(path)
    if not p.exists() and (CONFIG_DIR / f"{path}.yaml").exists():
        p = CONFIG_DIR / f"{path}.yaml"
    with open(p) as f:
        return yaml.safe_load(f)


def set_dotted(cfg: dict[str, Any], key: str, value: Any) -> None:
    """Set cfg['a']['b'] for key 'a.b' in place, creating mappings on the way (ValueError where a
    step of the key is not a mapping)."""
    node = cfg
    parts = key.split(".")
    for k in parts[:-1]:
        node = node.setdefault(k, {})
        if not isinstance(node, dict):
            raise ValueError(f"{key}: {k} is not a mapping in the config")
    node[parts[-1]] = value


def apply_overrides(cfg: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Set dotted keys from 'a.b.c=value' strings (values parsed as YAML) on a copy of cfg."""
    cfg = copy.deepcopy(cfg)
    for item in overrides:
        if "=" not in item:
            raise ValueError(f"override {item!r} is not key=value")
        key, raw = item.split("=", 1)
        try:
            set_dotted(cfg, key, yaml.safe_load(raw))
        except ValueError as exc:
            raise ValueError(f"override {item!r}: {exc}") from None
    return cfg


def env_kwargs(cfg: dict[str, Any]) -> dict[str, Any]:
    """Keyword arguments of the reach environment from a config's env section."""
    return dict(cfg.get("env", {}))


def _make_callbacks(cfg: dict[str, Any], out: Path, venv, eval_cfg: dict[str, Any]):
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback

    from .protocols import targeting

    class EvalCallback(BaseCallback):
        """Every `freq` environment steps: a seeded targeting run, logged to TensorBoard and metrics.json."""

        def __init__(self) -> None:
            super().__init__()
            self.freq = int(eval_cfg.get("freq", 500_000))
            self.next_at = self.freq
            self.history: list[dict[str, Any]] = []
            self.t0 = time.perf_counter()

        def _on_training_start(self) -> None:
            self.next_at = self.num_timesteps + self.freq  # also right after a resume

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next_at:
                self.next_at += self.freq
                self.evaluate()
            return True

        def evaluate(self) -> dict[str, Any]:
            from .controllers import PolicyController

            ctrl = PolicyController.from_model(self.model, venv, cfg)
            res = targeting(ctrl, n_targets=int(eval_cfg.get("n_targets", 200)), seed=12345,
                            tolerance=float(eval_cfg.get("success_tolerance", 1e-3)),
                            max_steps=int(eval_cfg.get("max_steps", 50)), env=env_kwargs(cfg))
            m = res["metrics"]
            row = {"timesteps": int(self.num_timesteps), "wall_s": time.perf_counter() - self.t0,
                   "tolerance_mm": venv.venv.core.current_tolerance() * 1e3 if hasattr(venv, "venv") else None,
                   **{k: m[k] for k in ("success_rate", "mean_error_mm", "median_error_mm", "p95_error_mm",
                                        "mean_episode_length")}}
            if m.get("snaps") or env_kwargs(cfg).get("model") == "cosserat":
                row.update(snaps=m["snaps"], snapped_share=m["snapped_share"])  # the tubes' elastic jumps
            self.history.append(row)
            for k in ("success_rate", "mean_error_mm", "mean_episode_length"):
                self.logger.record(f"eval/{k}", row[k])
            self.logger.record("train/tolerance_mm", row["tolerance_mm"])
            (out / "metrics.json").write_text(json.dumps({"evaluations": self.history}, indent=2))
            print(f"[eval] t={row['timesteps']:>9d} wall={row['wall_s']:7.1f}s success={row['success_rate']:.3f} "
                  f"mean={row['mean_error_mm']:.3f} mm len={row['mean_episode_length']:.1f} "
                  f"tol={row['tolerance_mm']} mm" + (f" snaps={row['snaps']}" if "snaps" in row else ""), flush=True)
            return row

    class TrainInfoCallback(BaseCallback):
        """Logs training-episode error and success rate (from the env infos) to TensorBoard."""

        def __init__(self) -> None:
            super().__init__()
            self.err: list[float] = []
            self.succ: list[float] = []

        def _on_step(self) -> bool:
            for done, info in zip(self.locals["dones"], self.locals["infos"], strict=False):
                if done:
                    self.err.append(info["error"])
                    self.succ.append(float(info["is_success"]))
            if len(self.err) >= 1000:
                self.logger.record("train/final_error_mm", 1e3 * float(np.mean(self.err)))
                self.logger.record("train/success_rate", float(np.mean(self.succ)))
                self.err.clear()
                self.succ.clear()
            return True

    class WallBudgetCallback(BaseCallback):
        """Ends training once `max_wall_s` seconds of wall time have passed (the step budget stays the cap)."""

        def __init__(self, budget: float) -> None:
            super().__init__()
            self.budget = budget
            self.t0 = time.perf_counter()
            self.stopped_at: int | None = None

        def _on_training_start(self) -> None:
            self.t0 = time.perf_counter()

        def _on_step(self) -> bool:
            if time.perf_counter() - self.t0 < self.budget:
                return True
            self.stopped_at = int(self.num_timesteps)
            print(f"[budget] max_wall_s={self.budget:g} s reached at t={self.stopped_at}: training ends here",
                  flush=True)
            return False

    n_envs = int(cfg["n_envs"])
    ckpt = CheckpointCallback(save_freq=max(int(cfg.get("checkpoint_freq", 1_000_000)) // n_envs, 1),
                              save_path=str(out / "checkpoints"), name_prefix="model", save_vecnormalize=True)
    ev = EvalCallback()
    cbs = [ckpt, TrainInfoCallback(), ev]
    if cfg.get("max_wall_s") is not None:
        budget = float(cfg["max_wall_s"])
        if not budget > 0:
            raise ValueError(f"max_wall_s must be a positive number of seconds, got {cfg['max_wall_s']!r}")
        cbs.append(WallBudgetCallback(budget))
    return CallbackList(cbs), ev


def linear_decay_noise(n_actions: int, sigma_max: float, sigma_min: float, decay_steps: int,
                       steps_per_call: int = 1):
    """Zero-mean Gaussian action noise whose scale decays linearly ([DDPG-IK] eq. 7), an SB3 ActionNoise:

        σ_t = σ_max - (σ_max - σ_min) · min(1, t / T),  T = decay_steps,

    t counting environment steps. Seed 000 calls σ a variance but writes it as the scale of the
    noise; here σ is the standard deviation on each action in [-1, 1]. SB3 gives each of n_envs
    environments its own copy of the noise (VectorizedActionNoise) and calls it once per step of
    that environment, so steps_per_call = n_envs makes t the total steps of all environments (the
    count total_timesteps uses). reset() (episode end) keeps t: the decay runs over the training.
    """
    from stable_baselines3.common.noise import ActionNoise

    if not (sigma_max >= sigma_min >= 0.0 and decay_steps > 0 and steps_per_call >= 1):
        raise ValueError("action_noise_schedule needs sigma_max >= sigma_min >= 0 and decay_steps > 0")

    class LinearDecayNormalNoise(ActionNoise):
        """N(0, σ_t² I) with σ_t of [DDPG-IK] eq. 7 (see linear_decay_noise)."""

        def __init__(self) -> None:
            super().__init__()
            self.t = 0  # environment steps so far (all environments)

        def sigma(self) -> float:
            """σ_t at the current step count."""
            return sigma_max - (sigma_max - sigma_min) * min(1.0, self.t / decay_steps)

        def __call__(self) -> np.ndarray:
            s = self.sigma()
            self.t += steps_per_call
            return np.random.normal(0.0, 1.0, n_actions) * s

        def __repr__(self) -> str:
            return f"LinearDecayNormalNoise(sigma={sigma_max}->{sigma_min} over {decay_steps} steps, t={self.t})"

    return LinearDecayNormalNoise()


def build_model(cfg: dict[str, Any], venv, out: Path):
    """The SB3 model for cfg['algo'] with its algo_kwargs and policy_kwargs.

    TD3/DDPG exploration: algo_kwargs.action_noise_sd (constant Gaussian) or action_noise_schedule
    {sigma_max, sigma_min, decay_steps} (linearly decaying, [DDPG-IK] eq. 7; see linear_decay_noise).
    """
    import torch
    from stable_baselines3 import HerReplayBuffer
    from stable_baselines3.common.noise import NormalActionNoise

    algo = cfg["algo"].lower()
    kw = dict(cfg.get("algo_kwargs", {}))
    pk = dict(cfg.get("policy_kwargs", {}))
    if "activation_fn" in pk:
        pk["activation_fn"] = getattr(torch.nn, pk["activation_fn"])
    if "action_noise_sd" in kw and "action_noise_schedule" in kw:
        raise ValueError("algo_kwargs: give action_noise_sd or action_noise_schedule, not both")
    if algo in ("td3", "ddpg") and "action_noise_sd" in kw:
        sd = float(kw.pop("action_noise_sd"))
        n = venv.action_space.shape[0]
        kw["action_noise"] = NormalActionNoise(np.zeros(n), sd * np.ones(n))
    if algo in ("td3", "ddpg") and "action_noise_schedule" in kw:
        sch = dict(kw.pop("action_noise_schedule"))
        kw["action_noise"] = linear_decay_noise(venv.action_space.shape[0], float(sch["sigma_max"]),
                                                float(sch["sigma_min"]), int(float(sch["decay_steps"])),
                                                int(venv.num_envs))
    policy = "MlpPolicy"
    if cfg.get("her"):
        policy = "MultiInputPolicy"
        kw["replay_buffer_class"] = HerReplayBuffer
        kw["replay_buffer_kwargs"] = dict(cfg["her"])
    return algorithm(algo)(policy, venv, policy_kwargs=pk, seed=cfg.get("seed"), verbose=0,
                         tensorboard_log=str(out / "tb"), **kw)


def make_training_env(cfg: dict[str, Any], stats_path: Path | None = None):
    """Batched VecEnv (+ VecNormalize per cfg['normalize']) for training."""
    from stable_baselines3.common.vec_env import VecNormalize

    from ctr_sim.envs.vec import CtrReachVecEnv

    kwargs = env_kwargs(cfg)
    if kwargs.get("time_shaping") and "shaping_gamma" not in kwargs:  # the shaping's γ is the algorithm's
        kwargs["shaping_gamma"] = float(cfg.get("algo_kwargs", {}).get("gamma", 0.99))
    venv = CtrReachVecEnv(int(cfg["n_envs"]), seed=cfg.get("seed"), goal_env=bool(cfg.get("her")), **kwargs)
    norm = cfg.get("normalize") or {}
    if norm.get("obs") or norm.get("reward"):
        if stats_path is not None and stats_path.exists():
            venv = VecNormalize.load(str(stats_path), venv)
            venv.training = True
        else:
            gamma = float(cfg.get("algo_kwargs", {}).get("gamma", 0.99))
            venv = VecNormalize(venv, norm_obs=bool(norm.get("obs")), norm_reward=bool(norm.get("reward")),
                                clip_obs=float(norm.get("clip_obs", 10.0)), gamma=gamma)
    return venv


def save_outputs(model, venv, cfg: dict[str, Any], out: Path) -> None:
    """Write model, normalisation statistics, the exact config and the robot description."""
    from stable_baselines3.common.vec_env import VecNormalize

    out.mkdir(parents=True, exist_ok=True)
    model.save(str(out / "model.zip"))
    if isinstance(venv, VecNormalize):
        venv.save(str(out / "vecnormalize.pkl"))
        norm = ObsNormalisation.from_vecnormalize(venv).to_json()
        (out / "normalization.json").write_text(json.dumps(norm, indent=1))
    (out / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    base = venv.venv if isinstance(venv, VecNormalize) else venv
    robot = base.core.robot
    (out / "robot.yaml").write_text(yaml.safe_dump({**robot.to_dict(), "digest": robot.digest}, sort_keys=False))


POLICY_DIR = Path(__file__).parent / "policies"


def policy_folder(ref: str | Path) -> Path:
    """A trained policy folder: a path, or the name of a shipped one (policies/<name>)."""
    p = Path(ref)
    if not p.exists() and (POLICY_DIR / str(ref)).is_dir():
        p = POLICY_DIR / str(ref)
    if not (p / "model.zip").is_file():
        raise ValueError(f"init_from: {ref!r} is neither a policy folder with model.zip nor a shipped policy "
                         f"({sorted(d.name for d in POLICY_DIR.iterdir() if d.is_dir())})")
    return p


def _appended_inputs(saved: dict, own: dict) -> int | None:
    """How many observation features `own` (a policy's state dict) has beyond `saved` (appended, as
    observation.branch_features are): 0 for the same network, None where they differ otherwise."""
    if saved.keys() != own.keys():
        return None
    extra = 0
    for k, v in own.items():
        w = saved[k]
        if w.shape == v.shape:
            continue
        if w.ndim != 2 or w.shape[0] != v.shape[0] or w.shape[1] > v.shape[1]:
            return None
        if extra not in (0, v.shape[1] - w.shape[1]):
            return None
        extra = v.shape[1] - w.shape[1]
    return extra


def _pad_inputs(saved: dict, own: dict) -> dict:
    """The saved weights with zero columns for the inputs `own` appends (they start without effect)."""
    import torch

    out = {}
    for k, v in own.items():
        w = saved[k].to(v.dtype)
        if w.shape != v.shape:
            w = torch.cat([w, torch.zeros(v.shape[0], v.shape[1] - w.shape[1], dtype=v.dtype)], dim=1)
        out[k] = w
    return out


def init_from_policy(model, venv, folder: Path, stats_weight: float = 1e5) -> None:
    """Start training from a trained policy's weights and observation statistics (fine-tuning, e.g.
    the constant-curvature policy on the Cosserat model). The statistics count as `stats_weight`
    samples, so they adapt to the new environment without being thrown away. Features this config's
    observation appends (branch_features) start with zero weights and statistics 0 / 1."""
    from stable_baselines3.common.save_util import load_from_zip_file
    from stable_baselines3.common.vec_env import VecNormalize

    _, params, _ = load_from_zip_file(str(folder / "model.zip"), device="cpu")
    own = model.policy.state_dict()
    extra = _appended_inputs(params["policy"], own)
    if extra is None:
        raise ValueError(f"init_from: {folder} was trained on another observation or network than this "
                         f"config's")
    if extra:  # the padded network; its optimiser starts afresh (its moments have the old shapes)
        model.policy.load_state_dict(_pad_inputs(params["policy"], own))
    else:  # the same network: weights and optimiser state, as before
        model.set_parameters(str(folder / "model.zip"), exact_match=True, device="cpu")
    norm_file = folder / "normalization.json"
    if isinstance(venv, VecNormalize) and venv.norm_obs and norm_file.is_file():
        stats = ObsNormalisation.from_json(json.loads(norm_file.read_text())).flat_stats()
        size = venv.obs_rms.mean.shape[0]
        if stats is None or stats[0].shape != (size - extra,):
            raise ValueError(f"init_from: {folder} was trained on another observation than this config's")
        venv.obs_rms.mean[:], venv.obs_rms.var[:] = 0.0, 1.0
        venv.obs_rms.mean[:size - extra], venv.obs_rms.var[:size - extra] = stats
        venv.obs_rms.count = stats_weight
    if extra:
        print(f"init_from: {extra} observation features this config adds start with zero weights", flush=True)
    print(f"initialised from {folder}", flush=True)


def train(cfg: dict[str, Any], resume: Path | None = None) -> Path:
    """Train per cfg, writing everything into cfg['output_dir']; returns that folder."""
    import torch

    torch.set_num_threads(int(cfg.get("torch_threads", 1)))
    if cfg.get("algo", "").lower() not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}")
    out = Path(cfg.get("output_dir", "runs/run"))
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    stats = None if resume is None else Path(resume).with_name("vecnormalize.pkl")
    if resume is not None and not stats.exists():
        cands = sorted(Path(resume).parent.glob("*vecnormalize*.pkl"))
        stats = cands[-1] if cands else None
    venv = make_training_env(cfg, stats)
    if resume is not None:
        model = algorithm(cfg["algo"]).load(str(resume), env=venv, tensorboard_log=str(out / "tb"))
        base = venv.venv if hasattr(venv, "venv") else venv
        base.set_total_steps(model.num_timesteps)
    else:
        model = build_model(cfg, venv, out)
        if cfg.get("init_from"):
            init_from_policy(model, venv, policy_folder(cfg["init_from"]))
    callbacks, ev = _make_callbacks(cfg, out, venv, cfg.get("eval", {}))
    t0 = time.perf_counter()
    model.learn(total_timesteps=int(cfg["total_timesteps"]), callback=callbacks, progress_bar=True,
                reset_num_timesteps=resume is None, tb_log_name=cfg["algo"])
    wall = time.perf_counter() - t0
    save_outputs(model, venv, cfg, out)
    final = ev.evaluate()
    summary = {"evaluations": ev.history, "final": final, "train_wall_s": wall,
               "trained_timesteps": int(model.num_timesteps),
               "env_steps_per_s": int(model.num_timesteps) / wall}
    (out / "metrics.json").write_text(json.dumps(summary, indent=2))
    print(f"saved {out} ({wall:.0f} s, {summary['env_steps_per_s']:.0f} env steps/s)")
    return out


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point of ctr-train."""
    ap = argparse.ArgumentParser(prog="ctr-train", description=__doc__.splitlines()[0])
    ap.add_argument("config", help="YAML config (or the name of a shipped one: ppo, a2c, sac, td3, ddpg_her)")
    ap.add_argument("overrides", nargs="*", help="dotted overrides, e.g. total_timesteps=1e6 algo_kwargs.gamma=0.9")
    ap.add_argument("--output", help="output folder (overrides output_dir)")
    ap.add_argument("--resume", help="model .zip to continue training from")
    ap.add_argument("--seed", type=int)
    ap.add_argument("--install", action="store_true", help="copy the result into the package's shipped policy folder")
    args = ap.parse_intermixed_args(argv)  # options may come before or after the overrides
    cfg = apply_overrides(load_config(args.config), args.overrides)
    if args.output:
        cfg["output_dir"] = args.output
    if args.seed is not None:
        cfg["seed"] = args.seed
    cfg["total_timesteps"] = int(float(cfg["total_timesteps"]))
    out = train(cfg, Path(args.resume) if args.resume else None)
    if args.install:
        install_policy(out, cfg.get("policy_name", "rig_3tube_ppo"))
    return 0


SHIPPED_FILES = ("model.zip", "normalization.json", "config.yaml", "robot.yaml", "metrics.json")


def install_policy(run_dir: Path, name: str = "rig_3tube_ppo", checkpoint_steps: int | None = None) -> Path:
    """Copy a run's model (or a checkpoint), normalisation, config, robot, metrics into policies/<name>."""
    import shutil

    run_dir = Path(run_dir)
    dest = POLICY_DIR / name
    dest.mkdir(parents=True, exist_ok=True)
    for f in SHIPPED_FILES:
        if (run_dir / f).exists():
            shutil.copy2(run_dir / f, dest / f)
    if checkpoint_steps is not None:
        ck = run_dir / "checkpoints"
        shutil.copy2(ck / f"model_{checkpoint_steps}_steps.zip", dest / "model.zip")
        norm = ObsNormalisation.from_pickle(ck / f"model_vecnormalize_{checkpoint_steps}_steps.pkl").to_json()
        (dest / "normalization.json").write_text(json.dumps(norm, indent=1))
    if not (dest / "robot.yaml").exists():
        from ctr_description import DEFAULT_ROBOT, load_robot

        robot = load_robot(yaml.safe_load((dest / "config.yaml").read_text())["env"].get("robot", DEFAULT_ROBOT))
        (dest / "robot.yaml").write_text(yaml.safe_dump({**robot.to_dict(), "digest": robot.digest}, sort_keys=False))
    return dest


if __name__ == "__main__":
    sys.exit(main())
