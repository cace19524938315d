"""Every knob of warpkick in typed dataclasses: one config per stage, printable, saved in checkpoints.

A stage's defaults are these dataclasses' with the stage's own overrides (`warpkick.stages`:
`default_config(name, device, smoke)`, sized here by `sized`); the CLI (tyro) overrides any field,
e.g. `--sim.nworld 8192 --task.episode-length-s 20`; the fields every run sets have a short form
(`short`: `--nworld`, `--device`, `--iterations`, ...). Values the paper gives are the defaults; where
it is silent the default says so in its comment.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import typing
from pathlib import Path
from typing import Annotated, Literal

import tyro



SelfCollisions = Literal["full", "legs", "listed", "none"]


def short(flag: str):
    """A field's short command-line form, besides its `--section.field` name."""
    return tyro.conf.arg(aliases=(flag,))


def _weights_from_args(args: list[str]) -> dict[str, float]:
    if len(args) % 2:
        raise ValueError(f"expected NAME WEIGHT pairs, got {' '.join(args)!r}")
    return {name: float(weight) for name, weight in zip(args[::2], args[1::2])}


NamedWeights = Annotated[dict[str, float], tyro.constructors.PrimitiveConstructorSpec(
    nargs="*", metavar="NAME WEIGHT ...", instance_from_str=_weights_from_args,
    is_instance=lambda value: isinstance(value, dict),
    str_from_instance=lambda weights: [text for name, w in weights.items() for text in (name, f"{w:g}")])]
"""A dict of weights given as `--field NAME WEIGHT ...` pairs, whatever its default holds (tyro would make a
dict default's keys fixed fields of their own)."""


@dataclasses.dataclass
class SimConfig:
    nworld: Annotated[int, short("--nworld")] = 4096
    """Parallel worlds (environments)."""
    dt: float = 0.002
    """Physics timestep [s] (Booster Gym: 2 ms)."""
    substeps: int = 10
    """Physics steps per 50 Hz control step (dt x substeps = 0.02 s)."""
    solver_iterations: int = 4
    ls_iterations: int = 8
    nconmax: int = 32
    """Contacts allocated per world (the buffer is shared by all worlds; overflow is an error)."""
    njmax: int = 128
    """Constraint rows allocated per world; a world that needs more is reported and reset."""
    device: Annotated[str, short("--device")] = "auto"
    """Warp/torch device: 'auto' (cuda if present, else cpu), 'cpu', 'cuda', 'cuda:1', ..."""
    backend: Literal["auto", "mujoco_warp", "mujoco"] = "auto"
    """Who steps the physics (`warpkick.sim.physics`): 'mujoco_warp' (MJWarp on the device), 'mujoco' (C MuJoCo
    on the CPU's cores: the fast choice on a CPU); 'auto' is mujoco_warp on CUDA, mujoco on a CPU. The Warp
    kernels of the task run on the device in both."""
    threads: int = 0
    """Threads that step C MuJoCo's worlds (backend mujoco); 0: one per CPU core this process may use."""
    graph: bool = True
    """On CUDA, capture the whole env step once as a CUDA graph and replay it."""
    self_collisions: SelfCollisions = "full"
    """Which of the robot's geoms collide with each other (`warpkick.sim.t1.SELF_COLLISIONS`): 'full' is every
    pair the real body has (not on one body, not a body and its parent, as Booster's MJCF simulates it);
    'legs', 'listed' and 'none' are fewer, for speed and ablation studies."""
    robot_mjcf: str = ""
    """A T1 MJCF file to simulate instead of warpkick's own model (sim-to-sim: the maker's `T1_serial.xml`, or
    yours), with the scene's floor, ball and goals around it; '' is warpkick's model (`warpkick.sim.t1`)."""

    @property
    def control_dt(self) -> float:
        return self.dt * self.substeps

    def steps(self, seconds: float) -> int:
        """A duration in control steps (0 stays 0)."""
        return int(round(seconds / self.control_dt))


@dataclasses.dataclass
class SceneConfig:
    field_length: float = 14.0
    """RoboCup Adult-Size field, x extent [m]; goals on the end lines at x = +-field_length/2."""
    field_width: float = 9.0
    goal_width: float = 2.6
    """Clear opening between the posts [m]."""
    goal_height: float = 1.8
    post_radius: float = 0.05
    ball_radius: float = 0.11
    """RoboCup size 5."""
    ball_mass: float = 0.43
    ball_friction: float = 0.6
    """Sliding friction of the ball on the floor and the robot."""
    ball_rolling_friction: float = 0.002
    """Rolling friction [m] of the ball on the floor: a kicked ball slows down as on artificial turf."""
    foot_friction: float = 1.0
    """Sliding friction of feet on the floor (Booster Gym's terrain friction)."""

    @property
    def goal_x(self) -> float:
        return 0.5 * self.field_length


@dataclasses.dataclass
class ControlConfig:
    action_scale: float = 1.0
    """q_target = q_default + action_scale * action [rad] (Booster Gym: 1)."""
    action_clip: float = 1.0
    """Actions are clipped to +-action_clip before scaling (Booster Gym: 1)."""
    delay_substeps: tuple[int, int] = (0, 4)
    """Per-world actuation delay, in physics substeps, drawn uniformly at each reset (max < substeps)."""


@dataclasses.dataclass
class RandomizationConfig:
    """Per-world domain randomization (Booster Gym's ranges unless noted)."""

    enabled: bool = True
    kp_scale: tuple[float, float] = (0.95, 1.05)
    kd_scale: tuple[float, float] = (0.95, 1.05)
    joint_friction: tuple[float, float] = (0.0, 0.3)
    """Coulomb joint friction [N m]; narrower than Booster Gym's Isaac value, which is not in N m."""
    trunk_mass_scale: tuple[float, float] = (0.8, 1.2)
    link_mass_scale: tuple[float, float] = (0.98, 1.02)
    trunk_com_offset: tuple[float, float] = (-0.05, 0.05)
    """Per-axis CoM shift [m] of the trunk (Booster Gym: +-0.1; halved so that standing stays feasible)."""
    link_com_offset: tuple[float, float] = (-0.005, 0.005)
    foot_friction_scale: tuple[float, float] = (0.5, 1.5)
    ball_mass_scale: tuple[float, float] = (0.8, 1.2)
    ball_friction_scale: tuple[float, float] = (0.7, 1.3)
    push_interval_s: float = 5.0
    """A push (force + torque on the trunk) starts every push_interval_s, per world phase-shifted."""
    push_duration_s: float = 1.0
    push_force_std: float = 10.0
    """N, per horizontal axis."""
    push_torque_std: float = 2.0
    """N m, per axis."""
    init_joint_pos_std: float = 0.05
    init_base_lin_vel_std: float = 0.1


@dataclasses.dataclass
class PerceptionConfig:
    """What the student sees of the ball and goal (paper: Noise Modeling). The defaults are the paper's terms;
    `PerceptionConfig.robot()` is the perception the deploy stack delivers."""

    hfov_deg: float = 110.0
    vfov_deg: float = 70.0
    ball_rate_hz: float = 10.0
    ball_period_jitter: int = 1
    """Each ball update comes +-this many control steps from the nominal 10 Hz tick."""
    c_vel: float = 10.0
    """Noise std grows by |v_head| / c_vel [m per m/s]; the paper gives no value. 1 / c_vel is a timing error
    [s]; `robot()`'s is the camera's exposure and readout (docs/perception.md)."""
    c_min: float = 0.02
    """Noise std floor [m]; the paper gives no value."""
    max_range: float = 12.0
    """Beyond this distance [m] the detector sees no ball."""
    ball_latency_steps: tuple[int, int] = (0, 0)
    """Each detection shows the ball as the camera saw it this many control steps earlier (uniform in [lo,
    hi], at most `BALL_LATENCY_MAX_STEPS`, what the deploy runtime accepts), moved into the base frame of now
    as the runtime's transform does. The paper has none; `robot()`'s is the camera's frame, transfer, depth
    and detector times (an estimate, docs/perception.md)."""
    ball_miss_prob: float = 0.0
    """Probability that a due detection of a ball in view is missed. The paper has none; `robot()`'s is an
    estimate of a ball detector's misses, not measured on the T1 (docs/perception.md)."""
    ball_depth_noise: float = 0.0
    """Stereo depth error along the camera ray, sigma_z = ball_depth_noise * z^2 [1/m] (a stereo camera's
    error grows with the square of the depth); `robot()`'s is the T1's stereo camera's datasheet accuracy
    (docs/perception.md)."""
    goal_model: Literal["paper", "odometry"] = "paper"
    """How the goal is perceived. 'paper': the velocity noise above, white, every step. 'odometry': as the
    deploy runtime gets it (`warpkick.deploy.odometry.GoalTracker`), the true goal seen from a pose estimate
    that drifts from the episode's start: a random walk in the distance walked, `goal_drift_xy` and
    `goal_drift_yaw` per sqrt(m), with a heading error that turns every later step's displacement, as
    composing odometry steps onto a wrong heading does."""
    goal_drift_xy: float = 0.0095
    """'odometry': position drift per axis [m per sqrt(m) walked]; the default, with `goal_drift_yaw`'s,
    reproduces the shipped odometry's evaluated error (checkpoints/odometry/, tests/test_kernels_task.py);
    `robot()`'s is calibrated to the chase student's deploy runs (docs/perception.md)."""
    goal_drift_yaw: float = 0.0055
    """'odometry': heading drift [rad per sqrt(m) walked]; see `goal_drift_xy`."""

    @classmethod
    def robot(cls, **overrides) -> PerceptionConfig:
        """The perception the deploy stack delivers: detection latency, misses, stereo depth error, the goal
        from drifting odometry and the velocity term of the camera's timing error (`ROBOT_PERCEPTION`; each
        value's source and the command line that gives it: docs/perception.md)."""
        return cls(**{**ROBOT_PERCEPTION, **overrides})


def perception_problems(p: PerceptionConfig) -> list[str]:
    """What is wrong with the perception fields added beside the paper's (empty if nothing)."""
    problems = []
    lo, hi = p.ball_latency_steps
    if not 0 <= lo <= hi <= BALL_LATENCY_MAX_STEPS:
        problems.append(f"perception.ball_latency_steps {p.ball_latency_steps} must satisfy 0 <= lo <= hi <= "
                        f"{BALL_LATENCY_MAX_STEPS} (the deploy runtime drops detections older than one ball period)")
    if not 0 <= p.ball_miss_prob <= 1:
        problems.append(f"perception.ball_miss_prob must be in [0, 1], got {p.ball_miss_prob}")
    if p.ball_depth_noise < 0 or p.goal_drift_xy < 0 or p.goal_drift_yaw < 0:
        problems.append("perception.ball_depth_noise, goal_drift_xy and goal_drift_yaw must be >= 0")
    if p.goal_model not in ("paper", "odometry"):
        problems.append(f"perception.goal_model must be 'paper' or 'odometry', got {p.goal_model!r}")
    return problems


BALL_LATENCY_MAX_STEPS = 5
"""The longest ball latency [control steps]: the deploy runtime accepts detections up to one ball period
(0.1 s at 10 Hz, `deploy.perception.BallObserver.max_age_s`)."""

ROBOT_PERCEPTION = dict(c_vel=125.0, ball_latency_steps=(2, 4), ball_miss_prob=0.05, ball_depth_noise=0.00333,
                        goal_model="odometry", goal_drift_xy=0.03, goal_drift_yaw=0.017)
"""`PerceptionConfig.robot()`'s values, the fields it changes from the paper's."""


@dataclasses.dataclass
class TaskConfig:
    """The chase / kick task layout (paper: Environment Design)."""

    episode_length_s: float = 20.0
    ball_region_x: tuple[float, float] = (-1.5, 6.5)
    ball_region_y: tuple[float, float] = (-4.0, 4.0)
    robot_annulus: tuple[float, float] = (0.5, 4.0)
    """Robot start distance from the ball [m]: 0.5-4 for chase, 0.5-2 for kick."""
    replace_annulus: tuple[float, float] = (0.5, 2.0)
    """A ball that leaves the field is re-placed this far from its episode start position."""
    ball_push_interval_s: float = 0.0
    """Every this many seconds the ball gets a random velocity kick (kick: 4 s); 0 disables."""
    ball_push_speed: float = 0.1
    """Per-axis U[-v, v] velocity of the ball push [m/s]."""
    lin_speed: tuple[float, float] = (0.4, 1.0)
    """|v^x| of the chase command [m/s], drawn per episode."""
    yaw_rate: tuple[float, float] = (0.5, 1.0)
    """omega^z of the chase command [rad/s], drawn per episode."""
    yaw_deadband: float = 0.1
    """|theta| below this [rad] commands no turn (0 = the paper's plain sign(theta))."""
    gait_frequency: tuple[float, float] = (1.2, 2.0)
    """Gait cycle frequency [Hz], drawn per episode (Booster Gym: 1-2)."""
    tracking_sigma: float = 0.25
    base_height_target: float = 0.68
    swing_period: float = 0.2
    feet_distance_ref: float = 0.2
    terminate_height: float = 0.45
    """An episode ends when the trunk drops below this [m] (a fall)."""
    only_positive_rewards: bool = True
    """Clip the per-step total reward at zero (Booster Gym; the paper does not say). kick: off, because
    clipped, a gait whose penalties outweigh its reward on many steps scores walking to the ball below
    standing, and a wrong-way touch costs nothing (docs/kick.md). The task and regularization sums are
    never clipped."""
    approach: Literal["ball", "behind_ball"] = "ball"
    """Where the chase commands point. 'ball' (chase, the paper): straight at the ball. 'behind_ball'
    (kick): at a point on the goal->ball line behind the ball, pulled toward the ball as the robot
    lines up (`approach_gain`), via a point beside the ball (`approach_clearance`) when the robot is
    on the goal side; so the tracking rewards lead round the ball and through it toward the goal
    instead of through it from any side. The observed command (magnitudes) is the same in both."""
    approach_gain: float = 2.5
    """behind_ball: the aim point is this many metres behind the ball per metre of lateral offset
    from the kick line. Larger lines up better and walks further (docs/kick.md has the trade)."""
    approach_clearance: float = 0.8
    """behind_ball: on the goal side the robot walks to a point this far [m] behind and as far beside
    the ball, clear of it by more than the ball's radius and half the robot's width."""
    ball_velocity_min: float | None = None
    """Lower bound [m/s] of the ball-velocity reward's v_ball . d (None: unbounded, as the paper
    writes it). kick: -1, so that the gait's random touches do not teach the warm-started policy to
    avoid the ball while a kick the wrong way still costs (docs/kick.md)."""
    ball_velocity_window_s: float = 0.0
    """Credit the ball's velocity only this long [s] after a robot touch (0: always, as the paper).
    kick: 2 s, most of a kick's roll into the goal, so that the random ball pushes (a disturbance, not
    the robot's doing) teach nothing (docs/kick.md)."""
    reward_weights: NamedWeights = dataclasses.field(default_factory=dict)
    """Overrides of the reward table's weights for this stage, by term name."""


@dataclasses.dataclass
class PPOConfig:
    """rsl_rl's PPO defaults, as Booster Gym uses them unless noted."""

    actor_hidden: tuple[int, ...] = (512, 256, 128)
    critic_hidden: tuple[int, ...] = (512, 256, 128)
    init_noise_std: float = 0.135
    """Booster Gym's initial log-std of -2: with the paper's action-rate weight (-1 per unit^2) a larger
    exploration noise makes every step's reward negative and, clipped at zero, uninformative."""
    learning_rate: float = 1e-3
    schedule: Literal["adaptive", "fixed"] = "adaptive"
    desired_kl: float = 0.01
    gamma: float = 0.99
    lam: float = 0.95
    clip_param: float = 0.2
    value_loss_coef: float = 1.0
    use_clipped_value_loss: bool = True
    entropy_coef: float = 0.005
    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    max_grad_norm: float = 1.0
    normalize_advantage: bool = True
    normalize_observations: bool = True
    learning_rate_bounds: tuple[float, float] = (1e-5, 1e-2)
    """The range the adaptive schedule keeps the policy's rate in (rsl_rl's)."""
    critic_learning_rate: float = 0.0
    """Adam's rate of the critics, fixed; 0: the policy's (rsl_rl's one optimizer, whose KL rule then sets the
    critic's rate as well). The KL rule measures how far the policy moves, so a warm-started policy's rate
    sits near its floor, too slow for a critic that must learn a new reward. adapt and kick: 1e-3, the
    teachers' initial rate (docs/training.md)."""


@dataclasses.dataclass
class StudentConfig:
    """The student network (paper: Student Policy), which `distill` trains and `adapt` refines: each frame
    of the history, normalized, -> an embedding; an encoder over time (a 1-D convolution, or a GRU) -> a
    latent; [latent, newest frame] -> MLP -> the actions' mean. The paper gives the history (50 frames),
    the 64-d latent and the MLP; the embedding and the encoder's layers are this project's choice."""

    encoder: Literal["conv", "gru"] = "conv"
    """The encoder over time: 'conv' (the paper's 1-D convolution, the conv_* fields) or 'gru' (a recurrent
    one, as mjlab's and IsaacLab's reference students; the gru_* fields). Either reads the whole history
    at each step (the GRU from a zero state at its oldest frame), so training and deploy see the same."""
    frame_embedding: int = 32
    """Features per frame (Linear + ELU) that the encoder reads: the convolution's channels, the GRU's input."""
    conv_channels: tuple[int, ...] = (32, 32, 32)
    conv_kernels: tuple[int, ...] = (6, 4, 3)
    conv_strides: tuple[int, ...] = (4, 2, 1)
    """Conv1d layers over time (ELU after each). Over 50 frames these end in 3 positions that see frames
    0-33, 8-41 and 16-49: every frame reaches the latent (layers that leave some out are refused)."""
    gru_hidden: int = 64
    gru_layers: int = 1
    """The GRU's state size and stacked layers: it reads the embedded frames oldest first, and its last
    layer's state after the newest frame is the feature the latent maps."""
    latent_dim: int = 64
    """The encoder's output: a linear map of the last layer's features (the convolution's at every
    position, the GRU's final state; paper: 64)."""
    hidden: tuple[int, ...] = (256, 256, 128)
    """The MLP on [latent, newest normalized frame] (paper: 256-256-128)."""
    conv_matmul: bool = True
    """Compute the Conv1d layers in training as one matrix product per layer, the history kept (batch,
    time, channels) throughout (`modules.conv_as_matmul`): the same weights and numbers as cuDNN's
    convolution (a test), without its layout transposes. In its first form (over unfolded windows) it cut
    an H100's adapt update by a quarter and its distill update by a third at the same results
    (benchmarks/RESULTS.md); the strided-block form it has now trains as fast on the H100, and on a CPU it
    is as fast as Conv1d. `--student.no-conv-matmul` gives torch's Conv1d. Export and deploy always build the
    Conv1d form."""
    frame_store: bool = False
    """Keep a rollout's histories (adapt) as frames: each frame stored once instead of in each of the H
    histories that hold it, and embedded once per gradient step; the same numbers in 1 / H of the memory, but
    slower at 4096 worlds on an H100 (benchmarks/RESULTS.md), so only for more worlds than memory allows."""
    world_batches: bool = False
    """The students' minibatches of whole worlds' steps, the Conv1d encoder run once per world over its
    frames (`Student.forward_worlds`) instead of once per history: each frame embedded once per minibatch
    where a minibatch of random samples embeds it in each of up to T histories. adapt: every step of the
    rollout of num_envs / num_mini_batches worlds (the histories kept as frames); distill: dagger.
    mini_batch_size // runner.steps_per_env windows of steps_per_env steps of a world, drawn from the
    buffer's. The same networks and numbers per sample; the minibatches group a world's steps, as rsl_rl's
    recurrent policies do. Not yet timed on a GPU, nor its training results checked
    (benchmarks/RESULTS.md); the Conv1d encoder only."""
    init_noise_std: float = 0.135
    """Std of the student's Gaussian around its mean where distillation does not start it at its teacher's
    (`dagger.copy_teacher_std`): DAgger's student acts with the mean and, with the MSE loss, never changes
    it; N-P3O samples from it, the Gaussian NLL learns it."""
    normalize_frames: bool = True
    """Learn an empirical normalizer of the student frames during distillation, as the teachers' PPO does
    (updated with each step's newest frame, applied to every frame of the history), frozen in eval/export."""


@dataclasses.dataclass
class DAggerConfig:
    """Distillation by DAgger (Ross et al. 2011): the student acts, the frozen teacher labels every visited
    state with its mean action from the privileged observation, the student regresses the labels of an
    aggregation buffer on the device."""

    teacher: Annotated[str, short("--teacher")] = ""
    """The teacher's checkpoint (stage chase or kick). The CLI takes its task, scene, randomization,
    control and physics (dt, substeps, solver) sections as this run's defaults, so the student practises
    the teacher's task with its control settings; options given on the command line still override them."""
    task: str = ""
    """The task the student practises (chase or kick): its teacher checkpoint's stage, which the CLI records
    from --teacher; the student's episodes are scored with that stage's column of the reward table."""
    beta_start: float = 1.0
    """beta: the probability that a world applies the teacher's action instead of the student's at a step
    (Ross et al.'s mixture policy), at the first update."""
    beta_end: float = 0.0
    beta_anneal_iterations: int = 50
    """beta falls linearly from beta_start to beta_end over this many updates, then stays there."""
    buffer_size: int = 393216
    """Labelled samples the aggregation buffer keeps on the device, the newest ones (FIFO); at least one
    iteration's. Kept as frames (`storage.HistoryBuffer`), a sample costs one frame and its label."""
    mini_batch_size: int = 8192
    num_mini_batches: int = 24
    """Gradient steps per update, on minibatches drawn from the whole buffer, each held sample once
    before any is drawn again."""
    learning_rate: float = 5e-4
    """Adam's rate, fixed."""
    max_grad_norm: float = 1.0
    copy_teacher_std: bool = True
    """Start the student's Gaussian std at its teacher's, per joint, instead of `student.init_noise_std`:
    the std N-P3O's rollouts sample at in `adapt` (the MSE loss never changes it), so the student explores
    as its teacher did at the end of its training, not at a noise that makes even its teacher's gait fall
    and pay a multiple of its cost (docs/adaptation.md)."""
    beta_hold_error: float = 0.0
    """> 0: the anneal advances only after rollouts where the student's action MSE (on the states it met, its
    own actions against the labels) is at most this, so the teacher hands over no faster than the student
    keeps up; 0: by the update count alone."""
    loss_weights: NamedWeights = dataclasses.field(default_factory=dict)
    """Weight of each joint group's squared error in the imitation loss (groups of `JOINT_GROUP_NAMES`, 1 where
    not named): the head follows a ball the student may not see, and its error can outweigh the legs'."""
    clip_labels: bool = True
    """Clip the teacher's actions to +-control.action_clip, as the env applies them, before the student
    learns them: past the clip a label is a difference the robot never sees."""
    loss: Literal["mse", "gaussian_nll"] = "mse"
    """The imitation loss on the teacher's mean action: the mean squared error of the student's mean, or
    the negative log-likelihood of the teacher's action under the student's Gaussian (learns its std too)."""


JOINT_GROUP_NAMES = ("legs", "waist", "arms", "head")
"""The T1's joint groups, which per-group options name (`sim.t1.JOINT_GROUPS` maps each to its joints;
named here so that a config needs no robot model, nor MuJoCo, to be read)."""


@dataclasses.dataclass
class WarmStartConfig:
    """What a run that starts from another stage's checkpoint (`--init`: kick from the chase teacher, adapt
    from a distilled student) does with what it takes: its critics, its action std and its learning rate.
    Applied once, when the run starts; a resumed run continues as it was. A converged teacher samples
    at a small std and, under the KL rule, at a rate near its floor: its KL for a given change of the
    mean grows as 1 / std^2, so it keeps the rate low, and it explores no further from its gait than that
    std (docs/kick.md)."""

    critic_warmup_iterations: int = 0
    """Updates at the start that train the critics alone on the run's rollouts, the policy (mean and std)
    and its rate held, with unclipped value losses (counted in runner.iterations): a critic fitted to the
    previous stage's reward, or a new one, gives advantages that are mostly its own error. kick: 20;
    adapt: 50, the new cost critic's fitting time (CPU: 20; smoke runs 5; docs/adaptation.md)."""
    std_of: str = ""
    """The action std (per joint) the run starts from, before `std_scale` / `std_min`: '' the inherited
    one; `teacher` that of the teacher that distilled the `--init` student (its `dagger.teacher`; the
    inherited one for a checkpoint that is no distilled student): what a student distilled with
    `dagger.copy_teacher_std` samples at anyway, and one distilled before it (the shipped chase student)
    starts as it would have; or a checkpoint's path. adapt: `teacher`."""
    std_scale: dict[str, float] = dataclasses.field(default_factory=lambda: dict.fromkeys(JOINT_GROUP_NAMES, 1.0))
    """PPO: joint group (`sim.t1.JOINT_GROUPS`: legs, waist, arms, head) -> factor on the inherited action
    std of its joints (`--warm-start.std-scale.legs 1.5`); 1 (or a group not named) keeps its std."""

    @property
    def scales_std(self) -> bool:
        return any(factor != 1.0 for factor in self.std_scale.values())
    std_min: float = 0.0
    """PPO: every joint's inherited std (after `std_scale`) raised to at least this [rad]; 0: no floor."""
    learning_rate: float = 0.0
    """PPO: the policy's rate at the start; 0: the one the checkpoint's KL rule reached."""


@dataclasses.dataclass
class NP3OConfig:
    """N-P3O's own knobs (the `adapt` stage); the PPO ones it shares (clip, epochs, minibatches, learning
    rate and its KL rule, gamma, lambda, entropy, networks) are `ppo`'s."""

    cost_limit: float | None = None
    """h: the per-step regularization cost (the regularization penalties; survival, a bonus, counts in
    the objective: `np3o.objective_and_cost`) the constraint allows. The adapt stage's default is 1.5 x
    the chase gait's per-step cost in its env at the student's action std, measured by `python -m
    warpkick.eval.cost_limit` into `warpkick/records/adapt_cost_limit.json` (paper: 1.5 x the
    per-step average regularization cost of a walking gait); a distilled student that samples at
    another std is refused."""
    cost_limit_source: str = ""
    """Where `cost_limit` comes from: the measurement's policy and settings (give one with a limit of
    your own)."""
    term_limits: NamedWeights = dataclasses.field(default_factory=dict)
    """Further constraints beside h, each its own cost channel, on reward-table terms' raw (unweighted)
    values: `A LIMIT` holds A per step at or under LIMIT (`ang_speed 3.5`), `A/B LIMIT` A's mean over the
    steps B marks, sum A / sum B (`power_near_ball/near_ball 400`: the joints' power over the steps with the
    ball within 0.5 m, the evaluation's energy metric, <= 400 W). A channel is scaled by h / its limit, so
    that every channel's critic and value clip work at the regularization cost's scale
    (docs/adaptation.md). Default: none, the paper's one constraint."""
    kappa: float = 1.0
    """Coefficient of the penalty after the warm-up (the cap of the rsl_rl port's schedule)."""
    kappa_initial: float = 0.1
    """Coefficient of the penalty at the first update (the port's initial cost scale)."""
    kappa_warmup_iterations: int = 100
    """Updates over which the coefficient rises linearly from `kappa_initial` to `kappa` (about as long as
    the port's compounding schedule takes to its cap: docs/adaptation.md)."""
    cost_value_loss_coef: float = 1.0
    cost_critic_hidden: tuple[int, ...] = (512, 256, 128)


@dataclasses.dataclass
class PPOFixedConfig:
    """The `ppo_fixed` algorithm's knob (`--algorithm ppo_fixed`, the adapt stage's baseline): PPO with
    the regularization cost folded into the reward at a fixed coefficient instead of constrained."""

    cost_coefficient: float = 1.0
    """beta: r = objective - beta * cost (N-P3O's objective and cost), no constraint; the paper's PPO-1.0
    and PPO-1.5 ablations (with 1.0 the reward is the kick stage's)."""


RECORDS = Path(__file__).resolve().parent / "records"
"""The measured records that stage defaults read, shipped with the package (benchmarks and experiments,
which nothing reads by default, are the repository's `benchmarks/results/`)."""
COST_LIMIT_RECORD = RECORDS / "adapt_cost_limit.json"
"""The adapt stage's measured cost limit in the kick task, its provenance and spread (`python -m
warpkick.eval.cost_limit`); `stages.COST_LIMIT_RECORDS` names the record of each task."""


@dataclasses.dataclass
class RunnerConfig:
    iterations: Annotated[int, short("--iterations")] = 1500
    steps_per_env: int = 24
    """Rollout length per iteration."""
    save_interval: int = 50
    log_dir: str = "runs"
    run_name: str = ""
    """Subfolder of log_dir; default: '<stage>-<timestamp>'."""
    max_minutes: Annotated[float, short("--max-minutes")] = 0.0
    """Stop (and checkpoint) after this wall-clock budget; 0 = no limit."""
    seed: int = 1
    resume: Annotated[str, short("--resume")] = ""
    """Checkpoint to continue from (same stage): weights, optimizer, normalizer, iteration."""
    init: Annotated[str, short("--init")] = ""
    """Checkpoint whose policy warm-starts this stage (kick from a chase teacher)."""
    log_interval: int = 1
    """Print a progress line every this many iterations."""
    torch_threads: int = 0
    """Threads of the update on a CPU (`torch.set_num_threads`); 0: picked from other jobs' load when the
    run starts (the cores busy over a second while it waits): every core this process may use on a free
    machine, one where other jobs already keep half the cores busy, where more threads only contend
    (docs/training.md). The progress line and `perf/torch_threads` say what was picked."""
    update_graphs: bool = True
    """On a GPU, each minibatch's gradient step as a replay of a captured CUDA graph (`learn.graphs`): the
    same arithmetic without dispatching its kernels one by one from Python."""
    rollout_graphs: bool = False
    """On a GPU, each rollout step's acting (normalizer, networks, sampling) and storing of the env's answer
    as replays of CUDA graphs captured per step index (`learn.graphs`), between the env's own replays."""
    update_precision: Literal["fp32", "tf32", "bf16"] = "fp32"
    """The update's arithmetic on a GPU: fp32; tf32 (matrix products on the tensor cores with a 10-bit
    mantissa); bf16 (the forward passes under bf16 autocast, losses and optimizer state in fp32; the adapt
    stage's rollout keeps the student's histories in bf16, which its first layer rounds them to anyway). The
    rollouts always act in fp32."""
    overwrite: Annotated[bool, short("--overwrite")] = False
    """Replace the run in an existing run folder (every file of that run is removed first)."""
    keep: int = 0
    """How many of the checkpoint history's `model_<iteration>.pt` files (one per save, beside
    checkpoint.pt) to keep, the newest; 0 keeps every one."""
    video_interval: int = 0
    """Record a clip of world 0 every this many iterations into videos/ and the loggers (IsaacLab's
    --video); 0: none. Rendering it pauses training for a few seconds on the host."""
    video_length_s: float = 4.0
    """Length of a training clip [s] (IsaacLab's 200 steps); its recording spans as many iterations as it takes."""
    video_size: tuple[int, int] = (480, 272)
    """Width and height of a training clip [pixels], even numbers up to 1280 x 720."""
    logger: Literal["tensorboard", "wandb"] = "tensorboard"
    """tensorboard: event files in the run folder. wandb: those and Weights & Biases (pip install -e
    ".[wandb]"), whose files go to the run folder's wandb/."""
    wandb_project: str = "warpkick"
    wandb_mode: Literal["online", "offline"] = "online"
    """offline: no network or account needed; `wandb sync` uploads the run folder's wandb/ later."""
    smoke: Annotated[bool, short("--smoke")] = False
    """Start from the stage's smoke configuration (32 worlds, 10 iterations): a check in a minute that
    everything runs end to end, which trains no policy (the tests' size)."""
    dry_run: Annotated[bool, short("--dry-run")] = False
    """Check everything, print the config (the fields changed from the stage's defaults) and exit: nothing
    is built or written."""
    collective_timeout_s: float = 600.0
    """Under torchrun: how long a rank waits in a collective for the others before it fails (a rank that
    died or hung then stops the job instead of leaving it waiting)."""


@dataclasses.dataclass
class StageConfig:
    stage: str = "chase"
    """A stage of `warpkick.stages.STAGES` (an unknown name is refused with their list)."""
    algorithm: str = ""
    """'': the stage's algorithm (`Stage.algorithm`); else one of the stage's baselines (`Stage.baselines`:
    adapt's `ppo_fixed`), a key of `warpkick.learn.algorithms.ALGORITHMS`."""
    sim: SimConfig = dataclasses.field(default_factory=SimConfig)
    scene: SceneConfig = dataclasses.field(default_factory=SceneConfig)
    control: ControlConfig = dataclasses.field(default_factory=ControlConfig)
    randomization: RandomizationConfig = dataclasses.field(default_factory=RandomizationConfig)
    perception: PerceptionConfig = dataclasses.field(default_factory=PerceptionConfig)
    task: TaskConfig = dataclasses.field(default_factory=TaskConfig)
    ppo: PPOConfig = dataclasses.field(default_factory=PPOConfig)
    student: StudentConfig = dataclasses.field(default_factory=StudentConfig)
    dagger: DAggerConfig = dataclasses.field(default_factory=DAggerConfig)
    np3o: NP3OConfig = dataclasses.field(default_factory=NP3OConfig)
    ppo_fixed: PPOFixedConfig = dataclasses.field(default_factory=PPOFixedConfig)
    warm_start: WarmStartConfig = dataclasses.field(default_factory=WarmStartConfig)
    runner: RunnerConfig = dataclasses.field(default_factory=RunnerConfig)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    @classmethod
    def from_dict(cls, data: dict) -> StageConfig:
        """A saved config; a field renamed since it was saved takes its new name (`RENAMED`), a field added
        since takes the value its run had (`ADDED`)."""
        return _from_dict(cls, upgraded(data))


ADDED = {"sim.self_collisions": "listed", "dagger.clip_labels": False, "runner.update_precision": "fp32",
         "student.encoder": "conv"}
"""Fields added after runs were saved, with the value that reproduces what a saved config without them
ran: the robot of every run before `sim.self_collisions` collided with itself only in the listed pairs,
a student before `dagger.clip_labels` learned the teacher's unclipped actions, every update before
`runner.update_precision` was fp32, and a student before `student.encoder` encoded its history with a
Conv1d."""


def with_added_fields(data: dict) -> dict:
    """A saved config (a dict) with the `ADDED` fields it lacks set to their values for old runs, and a
    run of PPO with a fixed coefficient from before it was its own algorithm (`np3o.cost_coefficient`
    beta) as `ppo_fixed` at beta."""
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in data.items()}
    for name, value in ADDED.items():
        section, _, field = name.partition(".")
        if isinstance(out.get(section), dict):
            out[section].setdefault(field, value)
    coefficient = out["np3o"].pop("cost_coefficient", None) if isinstance(out.get("np3o"), dict) else None
    if coefficient is not None:
        out["algorithm"], out["ppo_fixed"] = "ppo_fixed", {**out.get("ppo_fixed", {}), "cost_coefficient": coefficient}
    return out


RENAMED = {"np3o.critic_warmup_iterations": "warm_start.critic_warmup_iterations",
           "np3o.critic_learning_rate": "ppo.critic_learning_rate",
           "dagger.teacher_stage": "dagger.task",
           "dagger.normalize_observations": "student.normalize_frames"}
"""Fields renamed or moved to another section after runs were saved, old 'section.field' -> new."""


def with_renamed_fields(data: dict) -> dict:
    """A saved config (a dict) with its `RENAMED` fields under their new names (where it has both, the new one's
    value)."""
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in data.items()}
    for old, new in RENAMED.items():
        (old_section, old_field), (new_section, new_field) = old.split("."), new.split(".")
        if isinstance(out.get(old_section), dict) and old_field in out[old_section]:
            value = out[old_section].pop(old_field)
            out.setdefault(new_section, {}).setdefault(new_field, value)
    return out


def upgraded(data: dict) -> dict:
    """A saved config (a dict) as this code reads it: `RENAMED` fields under their new names, `ADDED` fields
    it lacks at their values for old runs."""
    return with_added_fields(with_renamed_fields(data))


def short_forms() -> dict[str, str]:
    """Each short option and the field it sets: {'--nworld': 'sim.nworld', ...} (from the `short` annotations)."""
    out = {}
    for section in dataclasses.fields(StageConfig):
        if not isinstance(section.default_factory, type):
            continue
        for name, hint in typing.get_type_hints(section.default_factory, include_extras=True).items():
            for meta in getattr(hint, "__metadata__", ()):
                out.update({alias: f"{section.name}.{name}" for alias in getattr(meta, "aliases", None) or ()})
    return out


def _from_dict(cls, data):
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue
        value = data[f.name]
        if dataclasses.is_dataclass(f.default_factory if f.default_factory is not dataclasses.MISSING else None):
            value = _from_dict(f.default_factory, value)
        elif isinstance(value, list):
            value = tuple(value)
        kwargs[f.name] = value
    return cls(**kwargs)


def robot_description(sim: dict) -> str:
    """Which body a run simulated, from its saved sim config: the model and its self-contacts (a config saved
    before `self_collisions` existed: listed)."""
    model = f"`{sim['robot_mjcf']}`" if sim.get("robot_mjcf") else "warpkick's T1"
    return f"{model} with self-collisions {sim.get('self_collisions', ADDED['sim.self_collisions'])}"


CPU_WORLDS = 512
"""Worlds of the CPU configuration: where C MuJoCo's rate per world is flat on a small CPU
(benchmarks/RESULTS.md), with PPO minibatches of a useful size (docs/training.md)."""
CPU_MINUTES = 5.0
"""The CPU configuration's wall-clock budget: a bounded first run that shows learning; --resume continues it."""


def with_fields(cfg: StageConfig, fields: dict[str, object]) -> StageConfig:
    """`cfg` with 'section.field' values set (a stage's defaults); an unknown field is an error."""
    out = copy.deepcopy(cfg)
    for name, value in fields.items():
        section, _, field = name.partition(".")
        target = getattr(out, section, None)
        if not dataclasses.is_dataclass(target) or field not in {f.name for f in dataclasses.fields(target)}:
            raise ValueError(f"{name!r} is not a field of the stage config (section.field, as in 'task.approach')")
        setattr(target, field, copy.deepcopy(value))
    return out


def sized(cfg: StageConfig, device: str, smoke: bool) -> StageConfig:
    """`cfg` at the size of a run on `device`: as it is on CUDA; on a CPU a training configuration for the C
    MuJoCo backend (`CPU_WORLDS` worlds, `CPU_MINUTES` of budget); with `smoke` the tiny one that checks in a
    minute that everything runs (the tests')."""
    cfg = copy.deepcopy(cfg)
    if smoke or not device.startswith("cuda"):
        cfg.runner.update_precision = "fp32"  # TF32 is a GPU's; bf16 autocast on a CPU is slower than fp32
    if smoke:
        cfg.runner.smoke = True
        cfg.sim.nworld = 32
        cfg.runner.iterations = 10
        cfg.runner.save_interval = 5
        cfg.dagger.buffer_size = 8 * cfg.sim.nworld * cfg.runner.steps_per_env
        cfg.dagger.mini_batch_size = 512
        cfg.dagger.num_mini_batches = 8
        cfg.dagger.beta_anneal_iterations = 5
        cfg.warm_start.critic_warmup_iterations = min(cfg.warm_start.critic_warmup_iterations, 5)
    elif not device.startswith("cuda"):
        cfg.sim.nworld = CPU_WORLDS
        cfg.runner.max_minutes = CPU_MINUTES
        cfg.runner.save_interval = 10
        # 8 iterations of histories, each update a sixth of them
        cfg.dagger.buffer_size = 8 * cfg.sim.nworld * cfg.runner.steps_per_env
        cfg.dagger.mini_batch_size = 2048
        cfg.dagger.num_mini_batches = 8
        cfg.warm_start.critic_warmup_iterations = min(cfg.warm_start.critic_warmup_iterations, 20)
    return cfg


def apply_overrides(cfg: StageConfig, args: tuple[str, ...] | list[str]) -> StageConfig:
    """`cfg` with command-line style overrides (`--task.approach ball ...`) applied, as the CLI does."""
    return tyro.cli(StageConfig, default=copy.deepcopy(cfg), args=list(args))


def _non_finite(value, name: str) -> list[str]:
    """'name = value' for every inf / NaN number in a config value (nested in tuples and dicts)."""
    if isinstance(value, dict):
        return [p for k, v in value.items() for p in _non_finite(v, f"{name}.{k}")]
    if isinstance(value, (tuple, list)):
        return [p for v in value for p in _non_finite(v, name)]
    return [f"{name} = {value}"] if isinstance(value, float) and not math.isfinite(value) else []


def field_problems(cfg: StageConfig) -> list[str]:
    """The values that would silently corrupt a run, each with what to do instead (`stages.validate` adds
    what the stage registry refuses, an algorithm's `config_problems` what it cannot train with)."""
    problems = [f"{p} is not a finite number" for section, values in cfg.to_dict().items()
                for p in _non_finite(values, section)]
    sim = cfg.sim
    if sim.nworld < 1:
        problems.append(f"sim.nworld must be >= 1, got {sim.nworld}")
    if sim.dt <= 0 or sim.substeps < 1:
        problems.append(f"sim.dt must be > 0 and sim.substeps >= 1, got {sim.dt} and {sim.substeps}")
    elif not 0.0 < sim.control_dt <= 0.1:
        problems.append(f"control period dt*substeps = {sim.control_dt:.4f} s is outside (0, 0.1]")
    if sim.robot_mjcf and not Path(sim.robot_mjcf).is_file():
        problems.append(f"sim.robot_mjcf {sim.robot_mjcf!r} is no file: give a T1 MJCF (the maker's T1_serial.xml) "
                        "or '' for warpkick's own model")
    lo, hi = cfg.control.delay_substeps
    if sim.substeps >= 1 and not 0 <= lo <= hi < sim.substeps:
        problems.append(f"control.delay_substeps {cfg.control.delay_substeps} must satisfy 0 <= lo <= hi < substeps")
    if cfg.control.action_scale <= 0 or cfg.control.action_clip <= 0:
        problems.append("control.action_scale and control.action_clip must be > 0")
    for name in ("ball_region_x", "ball_region_y", "robot_annulus", "replace_annulus", "lin_speed", "yaw_rate",
                 "gait_frequency"):
        a, b = getattr(cfg.task, name)
        if a > b:
            problems.append(f"task.{name} = ({a}, {b}) has min > max")
    half_l, half_w = cfg.scene.field_length / 2, cfg.scene.field_width / 2
    (x0, x1), (y0, y1) = cfg.task.ball_region_x, cfg.task.ball_region_y
    if x0 < -half_l or x1 > half_l or y0 < -half_w or y1 > half_w:
        problems.append(f"task ball region x {cfg.task.ball_region_x}, y {cfg.task.ball_region_y} leaves the "
                        f"{cfg.scene.field_length} x {cfg.scene.field_width} m field")
    if cfg.task.robot_annulus[0] < cfg.scene.ball_radius + 0.3:
        problems.append("task.robot_annulus inner radius must keep the robot clear of the ball (>= r_ball + 0.3 m)")
    if cfg.task.approach_gain < 0 or cfg.task.approach_clearance < 0:
        problems.append("task.approach_gain and task.approach_clearance must be >= 0")
    if cfg.task.ball_velocity_min is not None and not cfg.task.ball_velocity_min <= 0:
        problems.append(f"task.ball_velocity_min must be <= 0 (a floor under v_ball . d), got {cfg.task.ball_velocity_min}")
    if cfg.task.ball_velocity_window_s < 0:
        problems.append("task.ball_velocity_window_s must be >= 0 (0 credits the ball's velocity always)")
    if cfg.task.episode_length_s <= 0:
        problems.append("task.episode_length_s must be > 0")
    if not 0 < cfg.perception.hfov_deg < 180 or not 0 < cfg.perception.vfov_deg < 180:
        problems.append("perception fields of view must be in (0, 180) degrees")
    if cfg.perception.c_vel <= 0 or cfg.perception.c_min < 0:
        problems.append("perception.c_vel must be > 0 and perception.c_min >= 0")
    if sim.control_dt > 0 and not 0 < cfg.perception.ball_rate_hz <= 1.0 / sim.control_dt:
        problems.append(f"perception.ball_rate_hz must be in (0, {1.0 / sim.control_dt:.0f}]")
    problems += perception_problems(cfg.perception)
    ppo = cfg.ppo
    if not 0 < ppo.gamma <= 1 or not 0 <= ppo.lam <= 1:
        problems.append("ppo.gamma must be in (0, 1] and ppo.lam in [0, 1]")
    batch = sim.nworld * cfg.runner.steps_per_env
    if ppo.num_mini_batches < 1 or batch % ppo.num_mini_batches:
        problems.append(f"nworld * steps_per_env = {batch} must divide into ppo.num_mini_batches = {ppo.num_mini_batches}")
    if (cfg.student.world_batches and cfg.stage == "adapt" and ppo.num_mini_batches >= 1
            and sim.nworld % ppo.num_mini_batches):
        problems.append(f"student.world_batches splits the nworld = {sim.nworld} worlds evenly into "
                        f"ppo.num_mini_batches = {ppo.num_mini_batches}: give a count that divides them")
    window = cfg.runner.steps_per_env
    if cfg.student.world_batches and cfg.stage == "distill" and (
            (cfg.dagger.buffer_size // max(sim.nworld, 1)) % window or cfg.dagger.mini_batch_size < window):
        problems.append(f"student.world_batches draws DAgger's minibatches as windows of runner.steps_per_env = {window} "
                        f"steps of a world: give a dagger.buffer_size of a multiple of nworld x {window} "
                        f"= {sim.nworld * window} and a dagger.mini_batch_size of at least {window}")
    if cfg.student.world_batches and cfg.student.encoder != "conv":
        problems.append("student.world_batches runs the Conv1d encoder over whole worlds; the GRU encoder has no "
                        "such form: leave it off for student.encoder 'gru'")
    for value, name in ((ppo.learning_rate, "learning_rate"), (ppo.init_noise_std, "init_noise_std")):
        if not math.isfinite(value) or value <= 0:
            problems.append(f"ppo.{name} must be a positive number, got {value}")
    low, high = ppo.learning_rate_bounds
    if not 0 < low <= high:
        problems.append(f"ppo.learning_rate_bounds {ppo.learning_rate_bounds} must satisfy 0 < min <= max")
    if ppo.critic_learning_rate < 0:
        problems.append(f"ppo.critic_learning_rate must be >= 0 (0: the policy's rate), got {ppo.critic_learning_rate}")
    w = cfg.warm_start
    if w.critic_warmup_iterations < 0 or w.std_min < 0 or w.learning_rate < 0:
        problems.append("warm_start.critic_warmup_iterations, warm_start.std_min and warm_start.learning_rate must be "
                        f">= 0, got {w.critic_warmup_iterations}, {w.std_min}, {w.learning_rate}")
    if w.std_of not in ("", "teacher") and not Path(w.std_of).is_file():
        problems.append(f"warm_start.std_of {w.std_of!r} is no file: give a checkpoint, 'teacher' (the --init "
                        "student's teacher's std) or '' (the inherited std)")
    unknown_loss_groups = sorted(set(cfg.dagger.loss_weights) - set(JOINT_GROUP_NAMES))
    if unknown_loss_groups or any(not v >= 0 for v in cfg.dagger.loss_weights.values()):
        problems.append(f"dagger.loss_weights takes weights >= 0 of joint groups ({', '.join(JOINT_GROUP_NAMES)}), got "
                        f"{cfg.dagger.loss_weights}")
    unknown = sorted(set(w.std_scale) - set(JOINT_GROUP_NAMES))
    if unknown:
        problems.append(f"warm_start.std_scale names unknown joint groups {unknown}; groups: {', '.join(JOINT_GROUP_NAMES)}")
    bad = {g: f for g, f in w.std_scale.items() if not f > 0}
    if bad:
        problems.append(f"warm_start.std_scale factors must be > 0, got {bad}")
    r = cfg.runner
    for name in ("iterations", "steps_per_env", "save_interval", "log_interval"):
        if getattr(r, name) < 1:
            problems.append(f"runner.{name} must be >= 1, got {getattr(r, name)}")
    if r.max_minutes < 0:
        problems.append(f"runner.max_minutes must be >= 0 (0: no budget), got {r.max_minutes}")
    if r.keep < 0 or r.video_interval < 0:
        problems.append(f"runner.keep and runner.video_interval must be >= 0 (0: all / no clips), got {r.keep} and "
                        f"{r.video_interval}")
    if r.video_interval and r.video_length_s <= 0:
        problems.append(f"runner.video_length_s must be > 0, got {r.video_length_s}")
    width, height = r.video_size
    if not (0 < width <= 1280 and 0 < height <= 720 and width % 2 == 0 and height % 2 == 0):
        problems.append(f"runner.video_size {r.video_size} must be even numbers within 1280 x 720")
    return problems


def refuse(problems: list[str]) -> None:
    """Raise the ValueError that lists `problems` (nothing when there are none)."""
    if len(problems) == 1:
        raise ValueError(f"invalid config: {problems[0]}")
    if problems:
        raise ValueError("invalid config:\n  - " + "\n  - ".join(problems))
