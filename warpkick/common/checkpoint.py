"""Checkpoints: written atomically, checked on load against the stage and shapes that will use them.

Format 3 records every network of the stage's algorithm (`networks`: its input group, input shape,
hidden sizes and output shape, from `learn.algorithms`). Format 2 also kept format 1's `shapes`
(`num_obs`, `num_actions` and, with a critic, `num_critic_obs`) beside them, which loading drops; a
format-1 checkpoint (a PPO teacher, as the shipped ones) loads with its networks reconstructed from its
shapes and config.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import secrets
import shutil
import subprocess
from pathlib import Path

import torch

from warpkick.config import StageConfig

FORMAT = "warpkick-checkpoint/3"
READABLE_FORMATS = ("warpkick-checkpoint/1", "warpkick-checkpoint/2", FORMAT)
LATEST = "checkpoint.pt"
"""A run folder's latest checkpoint; `model_<iteration>.pt` beside it are the earlier saves (its history)."""
HISTORY_PREFIX, HISTORY_SUFFIX = "model_", ".pt"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used for what was asked (missing, wrong stage, wrong shapes)."""


def current_commit() -> str:
    """The code's commit: $WARPKICK_COMMIT (set where the checkout has no .git), else git, else 'unknown'."""
    if os.environ.get("WARPKICK_COMMIT"):
        return os.environ["WARPKICK_COMMIT"]
    here = Path(__file__).resolve().parent
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, check=True,
                                timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here, capture_output=True,
                               text=True, check=True, timeout=10).stdout.strip()
        return commit + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def git_state() -> str:
    """The code's commit, `git status --short` and `git diff HEAD` (what a run folder's git.diff holds;
    `git apply` reads it, skipping the header), or a line saying why there is none."""
    here = Path(__file__).resolve().parent

    def git(*args: str, cwd: Path = here) -> str:
        return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, check=True,
                              timeout=30).stdout

    try:
        top = Path(git("rev-parse", "--show-toplevel").strip())
        commit, status, diff = (git("rev-parse", "HEAD").strip(), git("status", "--short", cwd=top),
                                git("diff", "HEAD", cwd=top))
    except (OSError, subprocess.SubprocessError):
        return f"commit {current_commit()} (no git checkout here: no status or diff)\n"
    return f"commit {commit}\n\ngit status --short:\n{status}\ngit diff HEAD:\n{diff}"


def hardware_name(device: torch.device | str) -> str:
    """What cards and metrics name as the hardware: the GPU's model for a CUDA device, else 'cpu'."""
    device = torch.device(device)
    return torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"


def to_cpu(obj):
    """Tensors anywhere in nested dicts / lists moved to the CPU, so a checkpoint loads on any machine."""
    if isinstance(obj, torch.Tensor):
        return obj.detach().cpu()
    if isinstance(obj, dict):
        return {k: to_cpu(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(to_cpu(v) for v in obj)
    return obj


def all_finite(obj) -> bool:
    """Whether every floating-point tensor in nested dicts / lists is free of inf and NaN."""
    if isinstance(obj, torch.Tensor):
        return not obj.is_floating_point() or bool(torch.isfinite(obj).all())
    if isinstance(obj, dict):
        return all(all_finite(v) for v in obj.values())
    if isinstance(obj, (list, tuple)):
        return all(all_finite(v) for v in obj)
    return True


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def remove_orphans(path: str | Path) -> None:
    """Remove the temporary files of saves of `path` that were killed mid-write (kill -9, a lost node):
    those whose writing process (named in the file name) is gone."""
    path = Path(path)
    for tmp in path.parent.glob(f".{path.name}.*.tmp"):
        pid = tmp.name.removeprefix(f".{path.name}.").partition("-")[0]
        if not (pid.isdigit() and _alive(int(pid))):
            with contextlib.suppress(OSError):  # a folder that is not ours to clean
                tmp.unlink()


def save_checkpoint(path: str | Path, payload: dict) -> None:
    """Write to a temporary file beside `path`, then rename: a crash never leaves a half-written file,
    and what a killed save left is removed by the next one. Tensors are stored on the CPU; the file gets
    the usual mode (umask), not 0600."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_orphans(path)
    payload = to_cpu({"format": FORMAT, **payload})
    tmp = path.parent / f".{path.name}.{os.getpid()}-{secrets.token_hex(4)}.tmp"
    try:
        with open(tmp, "xb") as f:
            torch.save(payload, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def history_name(iteration: int) -> str:
    return f"{HISTORY_PREFIX}{iteration}{HISTORY_SUFFIX}"


def history(folder: str | Path) -> dict[int, Path]:
    """A run folder's `model_<iteration>.pt` files by iteration, oldest first."""
    found = {}
    for path in Path(folder).glob(f"{HISTORY_PREFIX}*{HISTORY_SUFFIX}"):
        iteration = path.name.removeprefix(HISTORY_PREFIX).removesuffix(HISTORY_SUFFIX)
        if iteration.isdigit():
            found[int(iteration)] = path
    return dict(sorted(found.items()))


def checkpoint_path(spec: str | Path) -> Path:
    """The checkpoint file a command-line argument names: a file; a run folder (its latest checkpoint,
    `checkpoint.pt`); or `<run folder>@<iteration>` (its `model_<iteration>.pt`)."""
    text = str(spec)
    folder, at, iteration = text.rpartition("@")
    if at and not Path(text).exists():
        if not iteration.isdigit():
            raise CheckpointError(f"{text}: after '@' comes an iteration (a number), as in runs/<run>@500")
        if not Path(folder).is_dir():
            raise CheckpointError(f"{text}: run folder {folder} does not exist")
        saved = history(folder)
        if int(iteration) not in saved:
            kept = ", ".join(map(str, saved)) if saved else "none"
            raise CheckpointError(f"{folder} has no checkpoint of iteration {iteration} ({history_name(int(iteration))}); "
                                  f"the iterations it kept: {kept}")
        return saved[int(iteration)]
    path = Path(text)
    if path.is_dir():
        if not (path / LATEST).is_file():
            raise CheckpointError(f"{path} holds no {LATEST}: it is not a run folder with a saved checkpoint")
        return path / LATEST
    return path


def link_checkpoint(path: Path, name: Path) -> None:
    """`name` becomes the checkpoint `path` (a hard link, or a copy where the file system has none),
    replacing a file of that name atomically."""
    tmp = name.parent / f".{name.name}.{os.getpid()}-{secrets.token_hex(4)}.tmp"
    try:
        try:
            os.link(path, tmp)
        except OSError:
            shutil.copyfile(path, tmp)
        os.replace(tmp, name)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def file_digest(path: str | Path) -> str:
    """SHA-256 of a file: what ties an evaluation to the exact checkpoint it evaluated."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict:
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=False)
    except Exception as e:
        raise CheckpointError(f"{path} is not a readable torch checkpoint ({type(e).__name__}: {e})") from e
    if not isinstance(ckpt, dict) or ckpt.get("format") not in READABLE_FORMATS:
        raise CheckpointError(f"{path} is not a warpkick checkpoint (expected format {FORMAT!r})")
    if "networks" not in ckpt:
        ckpt["networks"] = teacher_networks(ckpt)
    ckpt["networks"] = with_encoder_kind(ckpt["networks"])
    ckpt.pop("shapes", None)
    ckpt["config"] = with_inputs_where_they_are(ckpt["config"], path)
    return ckpt


INPUT_PATHS = ("dagger.teacher", "runner.init", "runner.resume", "warm_start.std_of")
"""The config fields that name another checkpoint: a run's inputs."""


def with_inputs_where_they_are(config: dict, path: Path) -> dict:
    """A saved config whose inputs (`INPUT_PATHS`) name where those checkpoints are now. A tree of runs that
    moved as a whole (a packed pipeline state unpacked in another folder, a copied runs/ folder) keeps
    its checkpoints where they were relative to each other: an input that is not where it was recorded, but
    lay below a folder above the run's own (its `runner.log_dir` then), is taken at the same place below
    the folder that stands there now."""
    log_dir = Path(config.get("runner", {}).get("log_dir", ""))
    if not log_dir.is_absolute():
        return config
    now = path.resolve().parent
    then = log_dir / now.name
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in config.items()}
    for name in INPUT_PATHS:
        section, field = name.split(".")
        recorded = out.get(section, {}).get(field) or ""
        if Path(recorded).is_absolute() and not Path(recorded).exists():
            out[section][field] = moved(Path(recorded), then, now)
    return out


def moved(recorded: Path, then: Path, now: Path) -> str:
    """`recorded`, which lay below `then` or one of its folders, at its place below the matching folder above
    `now`, where that exists; else as recorded (and whoever reads it says it is not there)."""
    for old, new in zip((then, *then.parents), (now, *now.parents)):
        if old == new:
            break
        if recorded.is_relative_to(old) and (new / recorded.relative_to(old)).exists():
            return str(new / recorded.relative_to(old))
    return str(recorded)


def teacher_networks(ckpt: dict) -> dict:
    """The networks of a format-1 checkpoint: a PPO teacher on the `teacher` observation group."""
    ppo, shapes = ckpt["config"]["ppo"], ckpt["shapes"]
    out = {"actor": {"input": "teacher", "input_shape": [shapes["num_obs"]], "hidden": list(ppo["actor_hidden"]),
                     "output_shape": [shapes["num_actions"]]},
           "critic": {"input": "teacher", "input_shape": [shapes["num_critic_obs"]],
                      "hidden": list(ppo["critic_hidden"]), "output_shape": [1]}}
    if ppo["normalize_observations"]:
        out["normalizer"] = {"input": "teacher", "input_shape": [shapes["num_obs"]]}
    return out


def student_networks(cfg: StageConfig, group: str, shape: tuple[int, ...], num_actions: int) -> dict:
    """The student's networks as checkpoints record them (`actor`, and its frame `normalizer`): DAgger's,
    and N-P3O's actor in `adapt`, which warm-starts from them."""
    s = cfg.student
    layers = ({"conv_channels": list(s.conv_channels), "conv_kernels": list(s.conv_kernels),
               "conv_strides": list(s.conv_strides)} if s.encoder == "conv" else
              {"gru_hidden": s.gru_hidden, "gru_layers": s.gru_layers})
    encoder = {"kind": s.encoder, "frame_embedding": s.frame_embedding, **layers, "latent_dim": s.latent_dim}
    out = {"actor": {"input": group, "input_shape": list(shape), "encoder": encoder, "hidden": list(s.hidden),
                     "output_shape": [num_actions]}}
    if cfg.student.normalize_frames:  # one frame's statistics, applied to every frame of the history
        out["normalizer"] = {"input": group, "input_shape": list(shape[1:])}
    return out


def with_encoder_kind(networks: dict) -> dict:
    """A checkpoint's networks with its student's encoder kind, which those saved before `student.encoder`
    do not record: their students are Conv1d ones."""
    encoder = networks.get("actor", {}).get("encoder")
    if encoder is None or "kind" in encoder:
        return networks
    return {**networks, "actor": {**networks["actor"], "encoder": {"kind": "conv", **encoder}}}


def layout_sizes(networks: dict) -> dict[str, int]:
    """What a stage's networks read and write, by format 1's names: the actor's observation size (a
    frame's, for a history), its actions and, where there is a critic, the critic's observation size."""
    shapes = {"num_obs": networks["actor"]["input_shape"][-1], "num_actions": networks["actor"]["output_shape"][0]}
    if "critic" in networks:
        shapes["num_critic_obs"] = networks["critic"]["input_shape"][0]
    return shapes


def check_compatible(ckpt: dict, path: str | Path, *, stages: tuple[str, ...], purpose: str,
                     shapes: dict[str, int], networks: dict | None = None, fresh: tuple[str, ...] | None = None) -> None:
    """Refuse a checkpoint from another stage, with other observation/action sizes (`shapes`, by
    `layout_sizes`' names) or, given `networks`, with other networks (input group, shapes, hidden sizes).
    With `fresh` (a warm start) only the networks in `networks` are compared, and those named in `fresh`
    may be missing from the checkpoint (with their sizes, e.g. a distilled student's `num_critic_obs`)."""
    if ckpt["stage"] not in stages:
        raise CheckpointError(
            f"{path} is a {ckpt['stage']!r} checkpoint; {purpose} needs one from stage {' or '.join(map(repr, stages))}")
    sizes = layout_sizes(ckpt["networks"])
    for key, expected in shapes.items():
        if fresh is not None and key not in sizes:  # the size of a network the warm start lacks
            continue
        if sizes.get(key) != expected:
            raise CheckpointError(f"{path} has {key} = {sizes.get(key)}, but {purpose} needs {expected}: it was trained "
                                  "with a different observation/action layout and cannot be loaded")
    if networks is None:
        return
    names = set(networks) | set(ckpt["networks"])
    if fresh is not None:
        names = {n for n in networks if n in ckpt["networks"] or n not in fresh}
    for name in sorted(names):
        got, expected = ckpt["networks"].get(name), networks.get(name)
        if got != expected:
            raise CheckpointError(f"{path} has the {name} network {got}, but {purpose} needs {expected}: give a "
                                  "checkpoint trained with the same network sizes (--ppo.actor-hidden, ...) and, "
                                  "for an adapted student's cost critic, the same cost channels (--np3o.term-limits)")
