"""Policies as the evaluation and the robot run them: built from a checkpoint, loaded with checks,
exported to TorchScript and ONNX with everything a runtime needs to drive the T1 (the files and their
metadata are `warpkick.common.exported`'s, which the runtime reads without this module).

A policy maps what it observes to the 23 joint actions, deterministically (the Gaussian's mean). Its
kind follows from the observation group its stage's actor reads (`stages.Stage.observations`):
- one vector (`teacher`: the chase and kick teachers): the frozen observation normalizer and the actor
  MLP, reading one `TEACHER_LAYOUT` vector: input `observation`, (batch, TEACHER_DIM).
- a history of frames (`history`: the distill student, and adapt's, which refines it): the frozen
  normalizer of frames and the student network (`modules.Student`, a Conv1d or a GRU over time), reading
  its last `HISTORY_LENGTH` `STUDENT_LAYOUT` frames, oldest first: input `history`, (batch, 50, STUDENT_DIM).

The exported files carry `PolicyMetadata` as JSON (TorchScript: the extra file `warpkick_policy.json`;
ONNX: the metadata property `warpkick_policy`), so `exported.read_metadata(path)` needs nothing but the file:
observation layout (names, dims, scales), action scale and clip, default pose, PD gains and effort
limits in the SDK's joint order, control period and substeps, the trained actuation delay, command
ranges, and where the policy came from (stage, checkpoint, its hash, training and export commits).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import torch
from torch import nn

from warpkick.common.checkpoint import CheckpointError, check_compatible, current_commit, load_checkpoint
from warpkick.common.exported import (
    ACTION_NAME,
    METADATA_FILE,
    METADATA_KEY,
    ExportError,
    ObservationField,
    PolicyMetadata,
    save_onnx,
    save_torchscript,
)
from warpkick.common.modules import EmpiricalNormalization, Student, mlp
from warpkick.config import StageConfig
from warpkick.kernels import observations
from warpkick.sim import t1
from warpkick.stages import STAGES


@dataclasses.dataclass(frozen=True)
class PolicyKind:
    """What a stage's policy reads: its actor's observation group, that group's shape and layout."""

    group: str

    @property
    def shape(self) -> tuple[int, ...]:
        return observations.GROUP_SHAPES[self.group]

    @property
    def reads_history(self) -> bool:
        return len(self.shape) == 2

    @property
    def input_name(self) -> str:
        return "history" if self.reads_history else "observation"

    @property
    def history_length(self) -> int:
        return self.shape[0] if self.reads_history else 1

    @property
    def layout(self) -> tuple:
        return observations.GROUP_LAYOUTS[self.group]


def policy_kind(stage: str) -> PolicyKind:
    return PolicyKind(STAGES[stage].observations["actor"])


# --- networks ------------------------------------------------------------------------------------


class NormalizedPolicy(nn.Module):
    """A policy as deployed: the frozen empirical normalizer (applied to every frame of a history), then the
    network that gives the actions' mean."""

    def __init__(self, network: nn.Module, mean: torch.Tensor, std: torch.Tensor):
        super().__init__()
        self.network = network
        self.register_buffer("mean", mean.detach().clone())
        self.register_buffer("std", std.detach().clone())

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        return self.network((inputs - self.mean) / self.std)


def frozen_normalizer(ckpt: dict, dim: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The mean and std of a checkpoint's empirical normalizer of its actor's input (zeros and ones without one)."""
    if "normalizer" not in ckpt["networks"]:
        return torch.zeros(dim), torch.ones(dim)
    normalizer = EmpiricalNormalization(dim)
    normalizer.load_state_dict(ckpt["normalizer"])
    return normalizer.mean, normalizer.std


def actor_weights(ckpt: dict, prefix: str) -> dict[str, torch.Tensor]:
    """The actor's parameters in a checkpoint's policy, the network's own names (after `prefix`)."""
    return {k.removeprefix(prefix): v for k, v in ckpt["policy"].items() if k.startswith(prefix)}


def actor_network(ckpt: dict, kind: PolicyKind) -> nn.Module:
    """The checkpoint's actor with its weights: an MLP on one vector (an actor-critic's `actor.`), or the
    student on a history (a student's own weights, or an actor-critic's `student.`)."""
    actor = ckpt["networks"]["actor"]
    if kind.reads_history:
        history_length, frame_dim = actor["input_shape"]
        network = Student(frame_dim, history_length, actor["output_shape"][0],
                          dataclasses.replace(StageConfig.from_dict(ckpt["config"]).student, conv_matmul=False))
        weights = actor_weights(ckpt, "student.") or ckpt["policy"]
    else:
        network = mlp(actor["input_shape"][0], tuple(actor["hidden"]), actor["output_shape"][0])
        weights = actor_weights(ckpt, "actor.")
    network.load_state_dict(weights)
    return network


def action_std(ckpt: dict) -> torch.Tensor:
    """A checkpoint's Gaussian std per action, from its learned log-std (an adapted student's under
    `student.`): what its rollouts sample at."""
    policy = ckpt["policy"]
    return policy.get("student.log_std", policy.get("log_std")).exp()


def start_std(ckpt: dict, std_of: str) -> torch.Tensor:
    """The std per action a warm start from `ckpt` begins at (`warm_start.std_of`, before its scaling):
    the checkpoint's own (''), its teacher's ('teacher': a distilled student's `dagger.teacher`; a
    checkpoint that no teacher distilled keeps its own), or that of the checkpoint at the path `std_of`."""
    if std_of == "teacher" and ckpt["stage"] != "distill":
        std_of = ""
    own = action_std(ckpt)
    if not std_of:
        return own
    path = ckpt["config"]["dagger"]["teacher"] if std_of == "teacher" else std_of
    if not Path(path).is_file():
        what = " (the student's teacher)" if std_of == "teacher" else ""
        raise CheckpointError(f"warm_start.std_of {std_of}: {path}{what} is not here: give --warm-start.std-of a "
                              "checkpoint that is, or '' for the student's own std")
    std = action_std(load_checkpoint(path))
    if std.shape != own.shape:
        raise CheckpointError(f"warm_start.std_of {std_of}: {path} has {len(std)} actions, the warm start's "
                              f"checkpoint {len(own)}")
    return std.to(own)


@dataclasses.dataclass
class Policy:
    module: nn.Module
    metadata: PolicyMetadata

    @torch.no_grad()
    def __call__(self, inputs: torch.Tensor) -> torch.Tensor:
        return self.module(inputs)


def file_sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def make_metadata(ckpt: dict, path: str | Path, kind: PolicyKind) -> PolicyMetadata:
    cfg = StageConfig.from_dict(ckpt["config"])
    t = cfg.task
    return PolicyMetadata(
        stage=ckpt["stage"], input_name=kind.input_name, history_length=kind.history_length,
        observation_layout=tuple(ObservationField(n, d, float(s), note) for n, d, s, note in kind.layout),
        num_actions=ckpt["networks"]["actor"]["output_shape"][0], joint_names=t1.JOINT_NAMES,
        action_scale=cfg.control.action_scale, action_clip=cfg.control.action_clip,
        default_joint_pos=tuple(float(x) for x in t1.DEFAULT_JOINT_POS), kp=tuple(float(x) for x in t1.KP),
        kd=tuple(float(x) for x in t1.KD), effort_limit=tuple(float(x) for x in t1.EFFORT_LIMIT),
        control_dt=cfg.sim.control_dt, sim_dt=cfg.sim.dt, substeps=cfg.sim.substeps,
        delay_substeps=tuple(cfg.control.delay_substeps), lin_speed=tuple(t.lin_speed), yaw_rate=tuple(t.yaw_rate),
        gait_frequency=tuple(t.gait_frequency), source_checkpoint=str(path), source_sha256=file_sha256(path),
        iteration=int(ckpt.get("iteration", 0)), train_commit=str(ckpt.get("commit", "unknown")),
        export_commit=current_commit(), config=json.loads(cfg.to_json()),
    )


def load_policy(path: str | Path, stages: tuple[str, ...] | None = None, purpose: str = "this policy") -> Policy:
    """The deterministic policy of a checkpoint, refused with a clear message when its stage is not one
    of `stages` (default: every stage) or its shapes do not match its stage's layout."""
    ckpt = load_checkpoint(path)
    if ckpt["stage"] not in STAGES:
        raise CheckpointError(f"{path} is a {ckpt['stage']!r} checkpoint, a stage this code does not know "
                              f"(stages: {', '.join(STAGES)})")
    kind = policy_kind(ckpt["stage"])
    check_compatible(ckpt, path, stages=tuple(STAGES) if stages is None else stages, purpose=purpose,
                     shapes={"num_obs": kind.shape[-1], "num_actions": t1.NUM_JOINTS})
    history = ckpt["networks"]["actor"]["input_shape"][:-1]
    if kind.reads_history and history != [kind.history_length]:
        raise CheckpointError(f"{path} reads a history of {history} frames, but {purpose} needs {kind.history_length}")
    module = NormalizedPolicy(actor_network(ckpt, kind), *frozen_normalizer(ckpt, kind.shape[-1])).eval()
    return Policy(module, make_metadata(ckpt, path, kind))


# --- export ---------------------------------------------------------------------------------------


def example_input(metadata: PolicyMetadata, batch: int = 1) -> torch.Tensor:
    return torch.zeros((batch, *metadata.input_shape), dtype=torch.float32)


def export(policy: Policy, out_dir: str | Path, overwrite: bool = False) -> dict[str, Path]:
    """Write policy.pt (TorchScript), policy.onnx and policy.json (the metadata, for people) to out_dir."""
    out_dir = Path(out_dir)
    paths = {"torchscript": out_dir / "policy.pt", "onnx": out_dir / "policy.onnx", "metadata": out_dir / "policy.json"}
    existing = [str(p) for p in paths.values() if p.exists()]
    if existing and not overwrite:
        raise ExportError(f"{', '.join(existing)} already exist; choose another --out or pass --overwrite")
    out_dir.mkdir(parents=True, exist_ok=True)
    meta_json = policy.metadata.to_json()
    save_torchscript(policy.module, paths["torchscript"], {METADATA_FILE: meta_json})
    # an example batch of 1 lets torch.export specialize the batch to 1 (a GRU student's is), which the ONNX
    # exporter would keep instead of failing
    save_onnx(policy.module, example_input(policy.metadata, 2), policy.metadata.input_name, ACTION_NAME,
              paths["onnx"], {METADATA_KEY: meta_json})
    paths["metadata"].write_text(meta_json)
    return paths
