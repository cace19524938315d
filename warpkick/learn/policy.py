"""Policies as the evaluation and the robot run them: built from a checkpoint, loaded with checks,
exported to TorchScript and ONNX with everything a runtime needs to drive the T1.

A policy maps what it observes to the 23 joint actions, deterministically (the Gaussian's mean):
- a teacher (`chase`, `kick`): the frozen observation normalizer and the actor MLP, reading one
  `TEACHER_LAYOUT` vector: input `observation`, (batch, TEACHER_DIM).
- a student (`distill`, and `adapt`, which refines it): the frozen normalizer of frames and the Conv1d
  student network (`modules.Student`), reading its last `HISTORY_LENGTH` `STUDENT_LAYOUT` frames,
  oldest first: input `history`, (batch, 50, STUDENT_DIM).

The exported files carry `PolicyMetadata` as JSON (TorchScript: the extra file `warpkick_policy.json`;
ONNX: the metadata property `warpkick_policy`), so `read_metadata(path)` needs nothing but the file:
observation layout (names, dims, scales), action scale and clip, default pose, PD gains and effort
limits in the SDK's joint order, control period and substeps, the trained actuation delay, command
ranges, and where the policy came from (stage, checkpoint, its hash, training and export commits).

    python -m warpkick.learn.policy export --checkpoint checkpoints/chase/checkpoint.pt --out exports/chase
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import sys
import warnings
from collections.abc import Callable
from pathlib import Path

import torch
import tyro
from torch import nn

from warpkick.config import StageConfig
from warpkick.kernels import observations
from warpkick.learn.checkpoint import CheckpointError, check_compatible, current_commit, load_checkpoint
from warpkick.learn.modules import ActorCritic, EmpiricalNormalization, Student
from warpkick.sim import t1

FORMAT = "warpkick-policy/1"
METADATA_FILE = "warpkick_policy.json"  # inside the TorchScript archive
METADATA_KEY = "warpkick_policy"  # ONNX metadata property
ACTION_NAME = "action"
ONNX_OPSET = 20


class ExportError(ValueError):
    """An exported policy file that cannot be used (missing, not an export, wrong format)."""


@dataclasses.dataclass(frozen=True)
class ObservationField:
    name: str
    dim: int
    scale: float
    note: str


@dataclasses.dataclass(frozen=True)
class PolicyMetadata:
    """What a runtime must know to feed a policy and turn its actions into joint commands."""

    stage: str
    input_name: str
    """'observation' (batch, dim) or 'history' (batch, history_length, dim), oldest frame first."""
    history_length: int
    observation_layout: tuple[ObservationField, ...]
    num_actions: int
    joint_names: tuple[str, ...]
    action_scale: float
    action_clip: float
    """q_target = default_joint_pos + action_scale * clip(action, -action_clip, action_clip)."""
    default_joint_pos: tuple[float, ...]
    kp: tuple[float, ...]
    kd: tuple[float, ...]
    effort_limit: tuple[float, ...]
    control_dt: float
    sim_dt: float
    substeps: int
    delay_substeps: tuple[int, int]
    """The actuation delay (physics substeps of the old target) the policy was trained with."""
    lin_speed: tuple[float, float]
    yaw_rate: tuple[float, float]
    gait_frequency: tuple[float, float]
    """Trained command ranges: |v^x| [m/s], w^z [rad/s], gait frequency [Hz]."""
    source_checkpoint: str
    source_sha256: str
    iteration: int
    train_commit: str
    export_commit: str
    config: dict
    """The checkpoint's full StageConfig (scene, perception, sim), for simulation backends."""
    format: str = FORMAT

    @property
    def observation_dim(self) -> int:
        return sum(f.dim for f in self.observation_layout)

    @property
    def input_shape(self) -> tuple[int, ...]:
        """One sample's input shape (without the batch)."""
        if self.input_name == "history":
            return (self.history_length, self.observation_dim)
        return (self.observation_dim,)

    def stage_config(self) -> StageConfig:
        return StageConfig.from_dict(self.config)

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=1)

    @classmethod
    def from_json(cls, text: str | bytes, source: str) -> PolicyMetadata:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise ExportError(f"{source}: the policy metadata is not valid JSON ({e}); re-export the policy") from e
        if data.get("format") != FORMAT:
            raise ExportError(f"{source}: policy metadata format {data.get('format')!r}, this code reads {FORMAT!r}; "
                              "re-export it with `python -m warpkick.learn.policy export`")
        data["observation_layout"] = tuple(ObservationField(**f) for f in data["observation_layout"])
        for key in ("joint_names", "default_joint_pos", "kp", "kd", "effort_limit", "delay_substeps", "lin_speed",
                    "yaw_rate", "gait_frequency"):
            data[key] = tuple(data[key])
        return cls(**data)


# --- networks ------------------------------------------------------------------------------------


class NormalizedActor(nn.Module):
    """A teacher as deployed: the frozen empirical normalizer, then the actor MLP (the action mean)."""

    def __init__(self, actor: nn.Module, mean: torch.Tensor, std: torch.Tensor):
        super().__init__()
        self.actor = actor
        self.register_buffer("mean", mean.detach().clone())
        self.register_buffer("std", std.detach().clone())

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return self.actor((observation - self.mean) / self.std)


def build_teacher(ckpt: dict, cfg: StageConfig) -> nn.Module:
    shapes = ckpt["shapes"]
    actor_critic = ActorCritic(shapes["num_obs"], shapes["num_critic_obs"], shapes["num_actions"],
                               cfg.ppo.actor_hidden, cfg.ppo.critic_hidden, cfg.ppo.init_noise_std)
    actor_critic.load_state_dict(ckpt["policy"])
    mean, std = frozen_normalizer(ckpt, shapes["num_obs"], cfg.ppo.normalize_observations)
    return NormalizedActor(actor_critic.actor, mean, std).eval()


class NormalizedStudent(nn.Module):
    """A student as deployed: the frozen normalizer applied to every frame, then the student network."""

    def __init__(self, student: Student, mean: torch.Tensor, std: torch.Tensor):
        super().__init__()
        self.student = student
        self.register_buffer("mean", mean.detach().clone())
        self.register_buffer("std", std.detach().clone())

    def forward(self, history: torch.Tensor) -> torch.Tensor:
        return self.student((history - self.mean) / self.std)


def frozen_normalizer(ckpt: dict, dim: int, enabled: bool) -> tuple[torch.Tensor, torch.Tensor]:
    """The mean and std of a checkpoint's empirical normalizer (zeros and ones without one)."""
    if not enabled:
        return torch.zeros(dim), torch.ones(dim)
    normalizer = EmpiricalNormalization(dim)
    normalizer.load_state_dict(ckpt["normalizer"])
    return normalizer.mean, normalizer.std


def build_student(ckpt: dict, cfg: StageConfig) -> nn.Module:
    shapes = ckpt["shapes"]
    history_length, frame_dim = ckpt["networks"]["actor"]["input_shape"]
    student = Student(frame_dim, history_length, shapes["num_actions"], cfg.student)
    student.load_state_dict(ckpt["policy"])
    mean, std = frozen_normalizer(ckpt, frame_dim, cfg.dagger.normalize_observations)
    return NormalizedStudent(student, mean, std).eval()


def build_adapted_student(ckpt: dict, cfg: StageConfig) -> nn.Module:
    """An `adapt` checkpoint's student: N-P3O's policy holds it under `student.`, beside the value critic."""
    student = {k.removeprefix("student."): v for k, v in ckpt["policy"].items() if k.startswith("student.")}
    return build_student({**ckpt, "policy": student}, cfg)


@dataclasses.dataclass(frozen=True)
class PolicyKind:
    build: Callable[[dict, StageConfig], nn.Module]
    layout: tuple
    input_name: str
    history_length: int


BUILDERS: dict[str, PolicyKind] = {
    "chase": PolicyKind(build_teacher, observations.TEACHER_LAYOUT, "observation", 1),
    "kick": PolicyKind(build_teacher, observations.TEACHER_LAYOUT, "observation", 1),
    "distill": PolicyKind(build_student, observations.STUDENT_LAYOUT, "history", observations.HISTORY_LENGTH),
    "adapt": PolicyKind(build_adapted_student, observations.STUDENT_LAYOUT, "history", observations.HISTORY_LENGTH),
}


def action_std(ckpt: dict) -> torch.Tensor:
    """A checkpoint's Gaussian std per action, from its learned log-std (an adapted student's under
    `student.`): what its rollouts sample at."""
    return ckpt["policy"]["student.log_std" if ckpt["stage"] == "adapt" else "log_std"].exp()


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
        num_actions=ckpt["shapes"]["num_actions"], joint_names=t1.JOINT_NAMES,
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
    of `stages` (default: every stage with a builder) or its shapes do not match the stage's layout."""
    stages = tuple(BUILDERS) if stages is None else stages
    ckpt = load_checkpoint(path)
    if ckpt["stage"] not in BUILDERS:
        raise CheckpointError(f"{path} is a {ckpt['stage']!r} checkpoint, and no policy builder exists for that "
                              f"stage yet (have: {', '.join(BUILDERS)})")
    kind = BUILDERS[ckpt["stage"]]
    dim = sum(d for _, d, _, _ in kind.layout)
    check_compatible(ckpt, path, stages=stages, purpose=purpose,
                     shapes={"num_obs": dim, "num_actions": t1.NUM_JOINTS})
    history = ckpt["networks"]["actor"]["input_shape"][:-1]
    if kind.input_name == "history" and history != [kind.history_length]:
        raise CheckpointError(f"{path} reads a history of {history} frames, but {purpose} needs {kind.history_length}")
    module = kind.build(ckpt, StageConfig.from_dict(ckpt["config"]))
    return Policy(module, make_metadata(ckpt, path, kind))


# --- export ---------------------------------------------------------------------------------------


def example_input(metadata: PolicyMetadata, batch: int = 1) -> torch.Tensor:
    return torch.zeros((batch, *metadata.input_shape), dtype=torch.float32)


def save_torchscript(module: nn.Module, path: Path, extra_files: dict[str, str]) -> None:
    with warnings.catch_warnings():
        # TorchScript is deprecated in torch >= 2.10 but is what C++/Python runtimes load without Python source
        warnings.filterwarnings("ignore", category=DeprecationWarning, message=r".*torch\.jit")
        scripted = torch.jit.script(module.eval())
        torch.jit.save(scripted, str(path), _extra_files=extra_files)


def load_torchscript(path: str | Path, extra_names: tuple[str, ...]) -> tuple[torch.jit.ScriptModule, dict[str, bytes]]:
    extra = dict.fromkeys(extra_names, "")
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=DeprecationWarning, message=r".*torch\.jit")
        module = torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
    return module, extra


def save_onnx(module: nn.Module, example: torch.Tensor, input_name: str, output_name: str, path: Path,
              metadata: dict[str, str]) -> None:
    """ONNX through torch.export (opset 20) with a dynamic batch; `metadata` goes into metadata_props."""
    # the exporter logs a line per torchvision op it skips and warns about torch's own pytree internals
    logging.getLogger("torch.onnx._internal.exporter._registration").setLevel(logging.ERROR)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=FutureWarning)
        program = torch.onnx.export(
            module.eval(), (example,), input_names=[input_name], output_names=[output_name],
            dynamic_shapes={input_name: {0: torch.export.Dim("batch")}}, dynamo=True, opset_version=ONNX_OPSET,
            verbose=False)
    program.model.metadata_props.update(metadata)
    program.save(str(path))


def onnx_metadata(path: str | Path) -> dict[str, str]:
    """An ONNX file's metadata properties; an ExportError where the file is not an ONNX model."""
    import onnx
    from google.protobuf.message import DecodeError

    try:
        model = onnx.load(str(path), load_external_data=False)
    except DecodeError as e:
        raise ExportError(f"{path} is not an exported network: it does not parse as ONNX ({e}); export a policy "
                          "with `python -m warpkick.learn.policy export --checkpoint CKPT --out DIR`") from e
    return {p.key: p.value for p in model.metadata_props}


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
    save_onnx(policy.module, example_input(policy.metadata), policy.metadata.input_name, ACTION_NAME, paths["onnx"],
              {METADATA_KEY: meta_json})
    paths["metadata"].write_text(meta_json)
    return paths


def read_metadata(path: str | Path) -> PolicyMetadata:
    """The metadata of an exported policy (.pt TorchScript, .onnx or the .json beside them)."""
    path = Path(path)
    if not path.is_file():
        raise ExportError(f"exported policy {path} does not exist; export one with "
                          "`python -m warpkick.learn.policy export --checkpoint CKPT --out DIR`")
    if path.suffix == ".json":
        return PolicyMetadata.from_json(path.read_text(), str(path))
    if path.suffix == ".onnx":
        props = onnx_metadata(path)
        if METADATA_KEY not in props:
            raise ExportError(f"{path} has no {METADATA_KEY!r} metadata: it was not exported by warpkick")
        return PolicyMetadata.from_json(props[METADATA_KEY], str(path))
    if path.suffix == ".pt":
        try:
            _, extra = load_torchscript(path, (METADATA_FILE,))
        except RuntimeError as e:
            raise ExportError(f"{path} is not a TorchScript archive ({e}); a training checkpoint must be exported "
                              "first: `python -m warpkick.learn.policy export --checkpoint ... --out ...`") from e
        if not extra[METADATA_FILE]:
            raise ExportError(f"{path} has no {METADATA_FILE}: it was not exported by warpkick")
        return PolicyMetadata.from_json(extra[METADATA_FILE], str(path))
    raise ExportError(f"{path}: an exported policy is a .pt (TorchScript) or .onnx file")


# --- CLI ------------------------------------------------------------------------------------------


@dataclasses.dataclass
class ExportArgs:
    checkpoint: str
    """Training checkpoint (checkpoint.pt of a run, or checkpoints/<stage>/checkpoint.pt)."""
    out: str
    """Folder for policy.pt, policy.onnx and policy.json."""
    overwrite: bool = False
    """Replace existing exported files in --out."""


def main(argv: list[str] | None = None) -> int:
    args = tyro.extras.subcommand_cli_from_dict({"export": ExportArgs}, args=argv, description=__doc__)
    try:
        policy = load_policy(args.checkpoint, purpose="the export")
        paths = export(policy, args.out, overwrite=args.overwrite)
    except (CheckpointError, ExportError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    m = policy.metadata
    print(f"exported the {m.stage!r} policy ({m.input_name} {list(m.input_shape)} -> {m.num_actions} actions, "
          f"control {m.control_dt * 1000:.0f} ms = {m.substeps} x {m.sim_dt * 1000:g} ms) to "
          + ", ".join(str(p) for p in paths.values()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
