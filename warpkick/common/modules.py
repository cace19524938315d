"""Networks: the teacher actor-critic (MLPs on the privileged state), the student (a 1-D convolution or
a GRU over its history of frames) and the empirical normalizer."""

from __future__ import annotations

import dataclasses
import itertools

import torch
from torch import nn
from torch.distributions import Normal

from warpkick.common import distributed
from warpkick.config import StageConfig, StudentConfig


def mlp(in_dim: int, hidden: tuple[int, ...], out_dim: int, activation: type[nn.Module] = nn.ELU) -> nn.Sequential:
    layers: list[nn.Module] = []
    dims = (in_dim, *hidden)
    for a, b in itertools.pairwise(dims):
        layers += [nn.Linear(a, b), activation()]
    layers.append(nn.Linear(dims[-1], out_dim))
    return nn.Sequential(*layers)


class EmpiricalNormalization(nn.Module):
    """Running mean / variance of observations (rsl_rl's), updated while training, frozen in eval()."""

    def __init__(self, dim: int, eps: float = 1e-2):
        super().__init__()
        self.eps = eps
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("var", torch.ones(dim))
        self.register_buffer("count", torch.zeros((), dtype=torch.long))

    @property
    def std(self) -> torch.Tensor:
        return torch.sqrt(self.var + self.eps * self.eps)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.training:
            self.update(x)
        return (x - self.mean) / self.std

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Fold in a batch: this rank's, merged with the other ranks' under torchrun (`distributed`)."""
        n, batch_mean, batch_var = distributed.merged_moments(x)
        total = self.count + n
        rate = n / total
        delta = batch_mean - self.mean
        self.mean += rate * delta
        self.var += rate * (batch_var - self.var + delta * (batch_mean - self.mean))
        self.count.copy_(total)


class ActorCritic(nn.Module):
    """Gaussian policy with a state-independent learned std; separate critic MLP."""

    def __init__(self, num_obs: int, num_critic_obs: int, num_actions: int, actor_hidden: tuple[int, ...],
                 critic_hidden: tuple[int, ...], init_noise_std: float):
        super().__init__()
        self.actor = mlp(num_obs, actor_hidden, num_actions)
        self.critic = mlp(num_critic_obs, critic_hidden, 1)
        self.log_std = nn.Parameter(torch.full((num_actions,), float(torch.log(torch.tensor(init_noise_std)))))

    def distribution(self, obs: torch.Tensor) -> Normal:
        mean = self.actor(obs).float()  # fp32 under bf16 autocast (`learn.precision`), as every output here
        # unchecked (as rsl_rl): a check reads the device each call, and a non-finite policy is caught once
        # per update by PPO instead of by an exception in the middle of it
        return Normal(mean, self.log_std.exp().expand_as(mean), validate_args=False)

    def evaluate(self, critic_obs: torch.Tensor) -> torch.Tensor:
        return self.critic(critic_obs).squeeze(-1).float()

    @property
    def action_std(self) -> torch.Tensor:
        return self.log_std.exp()


def build_policy(cfg: StageConfig, num_obs: int, num_actions: int) -> tuple[ActorCritic, nn.Module]:
    """A teacher's actor-critic (actor and critic on the same observation) and its observation normalizer."""
    policy = ActorCritic(num_obs, num_obs, num_actions, cfg.ppo.actor_hidden, cfg.ppo.critic_hidden,
                         cfg.ppo.init_noise_std)
    normalizer = EmpiricalNormalization(num_obs) if cfg.ppo.normalize_observations else nn.Identity()
    return policy, normalizer


def conv_receptive_fields(length: int, kernels: tuple[int, ...], strides: tuple[int, ...]) -> list[range]:
    """The input positions (frames) each output position of stacked valid Conv1d layers sees."""
    fields = [range(t, t + 1) for t in range(length)]
    for k, s in zip(kernels, strides):
        positions = (len(fields) - k) // s + 1
        if positions < 1:
            raise ValueError(f"a Conv1d layer of kernel {k} needs {k} positions, its input has {len(fields)}")
        fields = [range(fields[p * s].start, fields[p * s + k - 1].stop) for p in range(positions)]
    return fields


class TimeMajorConv1d(nn.Conv1d):
    """A Conv1d over (batch, time, channels) -> (batch, positions, out channels) as one matrix product
    (`conv_as_matmul`): its parameters, initialization and state-dict keys are nn.Conv1d's."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return conv_as_matmul(x, self)


def conv_as_matmul(x: torch.Tensor, conv: nn.Conv1d) -> torch.Tensor:
    """`conv` over x (batch, T, C_in) -> (batch, positions, C_out), one matrix product: the frames are
    grouped into blocks of `stride` (a reshape), and a position's window is its `ceil(k / stride)` blocks
    side by side, the weight's taps past k zero. No unfold, whose backward is a slow scatter on a GPU, and
    no layout transpose."""
    (k,), (s,) = conv.kernel_size, conv.stride
    batch, frames, channels = x.shape
    positions, blocks = (frames - k) // s + 1, -(-k // s)
    used = (positions - 1 + blocks) * s  # frames the blocks cover: past the last window's, they meet zero taps
    x = nn.functional.pad(x[:, :used], (0, 0, 0, max(0, used - frames)))
    grouped = x.reshape(batch, used // s, s * channels)  # block j: frames j*s .. j*s + s - 1, tap-major
    windows = torch.cat([grouped[:, j:j + positions] for j in range(blocks)], dim=-1)
    weight = nn.functional.pad(conv.weight, (0, blocks * s - k)).transpose(1, 2).flatten(1)  # (out, tap * in)
    return nn.functional.linear(windows, weight, conv.bias)


def conv_encoder(history_length: int, cfg: StudentConfig) -> tuple[nn.Sequential, int]:
    """The student's Conv1d layers over time (ELU after each) and the features they give a history
    (channels x positions), refused where they leave frames of the history out."""
    fields = conv_receptive_fields(history_length, cfg.conv_kernels, cfg.conv_strides)
    seen = set().union(*fields)
    if len(seen) != history_length:
        missing = sorted(set(range(history_length)) - seen)
        raise ValueError(f"the student's Conv1d layers (kernels {cfg.conv_kernels}, strides {cfg.conv_strides}) "
                         f"never see frames {missing} of the {history_length}: choose layers that cover them")
    layers: list[nn.Module] = []
    channels = (cfg.frame_embedding, *cfg.conv_channels)
    conv = TimeMajorConv1d if cfg.conv_matmul else nn.Conv1d
    for (c_in, c_out), k, s in zip(itertools.pairwise(channels), cfg.conv_kernels, cfg.conv_strides):
        layers += [conv(c_in, c_out, k, stride=s), nn.ELU()]
    return nn.Sequential(*layers), channels[-1] * len(fields)


@dataclasses.dataclass
class IndexedHistories:
    """A batch of histories as rows of a frame store: history b is `frames[rows[b]]` (H frames, oldest
    first); `storage.FrameStore` builds them without copying a history."""

    frames: torch.Tensor
    """(M, F) normalized frames."""
    rows: torch.Tensor
    """(batch, H) rows of `frames`, int64."""

    def materialize(self) -> torch.Tensor:
        """The (batch, H, F) histories themselves."""
        return self.frames[self.rows]


@dataclasses.dataclass
class WorldHistories:
    """Every step's history of some worlds over T steps (a rollout, or a window of DAgger's buffer), as
    those worlds' columns of frames: the history of step t of world w is columns t .. t + H - 1 of
    `frames[w]`, those before the first column of its episode the zero frame. `storage.RolloutStorage` and
    `storage.HistoryBuffer` build them for minibatches of whole worlds (`student.world_batches`); samples
    are step-major (t * W + w)."""

    frames: torch.Tensor
    """(W, H - 1 + T, F) normalized frames of each world: the rollout's first history, then each later
    step's newest frame."""
    zero: torch.Tensor
    """(F,) the cleared frame as stored."""
    episodes: torch.Tensor
    """(T, W) int64: each step's episode within the rollout (0: the one it began in)."""
    cuts: torch.Tensor
    """(K, W) int64: the column of episode k's first frame (0 where the columns hold it as the env gave it:
    a rollout's first episode, whose history the store keeps as it came)."""
    history_length: int

    def map_frames(self, f) -> WorldHistories:
        """The same histories with `f` applied to every frame (a normalizer)."""
        return dataclasses.replace(self, frames=f(self.frames), zero=f(self.zero))

    def materialize(self) -> torch.Tensor:
        """The (T * W, H, F) histories themselves."""
        steps, worlds = self.episodes.shape
        column = (torch.arange(steps, device=self.frames.device)[:, None, None]
                  + torch.arange(self.history_length, device=self.frames.device))  # (T, 1, H)
        cut = self.cuts.gather(0, self.episodes)[:, :, None]  # (T, W, 1)
        world = torch.arange(worlds, device=self.frames.device)[None, :, None]
        frames = self.frames[world, column.expand(steps, worlds, -1)]  # (T, W, H, F)
        return torch.where((column >= cut)[..., None], frames, self.zero).flatten(0, 1)


class Student(nn.Module):
    """The student policy: a history of normalized frames (batch, H, F), oldest first, -> the actions'
    mean (batch, A). Each frame is embedded, an encoder over time (`StudentConfig.encoder`) gives a latent,
    and an MLP reads [latent, newest frame]. The encoder is a Conv1d (channels = the embedding, so the
    history is transposed to (batch, E, H), never reshaped) whose last layer's features at every position
    are projected to the latent, or a GRU over the frames oldest first, from a zero state, whose last
    layer's final state is projected to it. A state-independent log-std makes it a Gaussian policy (as
    the teacher's)."""

    def __init__(self, frame_dim: int, history_length: int, num_actions: int, cfg: StudentConfig):
        super().__init__()
        self.history_length = history_length
        self.conv_matmul = cfg.conv_matmul
        self.embed = nn.Sequential(nn.Linear(frame_dim, cfg.frame_embedding), nn.ELU())
        if cfg.encoder == "conv":
            self.gru = None
            self.conv, features = conv_encoder(history_length, cfg)
            self.conv_positions = features // cfg.conv_channels[-1]
        elif cfg.encoder == "gru":
            self.conv = None
            self.gru = nn.GRU(cfg.frame_embedding, cfg.gru_hidden, cfg.gru_layers, batch_first=True)
            features = cfg.gru_hidden
        else:
            raise ValueError(f"student.encoder {cfg.encoder!r} is not one this code builds: give 'conv' or 'gru'")
        self.project = nn.Linear(features, cfg.latent_dim)
        self.mlp = mlp(cfg.latent_dim + frame_dim, cfg.hidden, num_actions)
        self.log_std = nn.Parameter(torch.full((num_actions,), float(torch.log(torch.tensor(cfg.init_noise_std)))))

    def encode_time(self, history: torch.Tensor) -> torch.Tensor:
        """The encoder's last layer over time (batch, features, positions): the convolution's, position p
        seeing the frames of its receptive field (`conv_receptive_fields`); the GRU's state after each
        frame, position t seeing frames 0..t."""
        embedded = self.embed(history)
        if self.gru is not None:
            return self.gru(embedded)[0].transpose(1, 2)
        return self.convolve(embedded)

    def convolve(self, embedded: torch.Tensor) -> torch.Tensor:
        """The Conv1d layers over embedded histories (batch, H, E) -> (batch, channels, positions), by cuDNN
        on (batch, E, H), or (`conv_matmul`) as one matrix product per layer in (batch, time, channels)
        (`TimeMajorConv1d`)."""
        if self.conv_matmul:
            return self.conv(embedded).transpose(1, 2)
        return self.conv(embedded.transpose(1, 2))

    def encode(self, embedded: torch.Tensor) -> torch.Tensor:
        """The latent (batch, latent_dim) of embedded histories (batch, H, E)."""
        if self.gru is not None:
            _, state = self.gru(embedded)  # (layers, batch, gru_hidden) after the newest frame
            return self.project(state[-1])
        return self.project(self.convolve(embedded).flatten(1))

    def forward(self, history: torch.Tensor) -> torch.Tensor:
        return self.head(self.encode(self.embed(history)), history[:, -1])

    def head(self, latent: torch.Tensor, newest: torch.Tensor) -> torch.Tensor:
        """The actions' mean from the encoder's latent and the newest frame."""
        return self.mlp(torch.cat([latent, newest], dim=-1))

    def forward_indexed(self, histories: IndexedHistories) -> torch.Tensor:
        """`forward` of histories given as rows of a frame store: each stored frame is embedded once,
        however many histories hold it (in a rollout of T steps a frame is in up to H of them)."""
        embedded = self.embed(histories.frames)[histories.rows]  # (batch, H, E)
        return self.head(self.encode(embedded), histories.frames[histories.rows[:, -1]])

    def forward_worlds(self, histories: WorldHistories) -> torch.Tensor:
        """`forward` of every step's history of whole worlds, (T * W, A) step-major, the Conv1d encoder run
        once per world and episode over its columns instead of once per history: each layer at stride 1,
        dilated by the strides of the layers before it, so that a history's features are the last layer's
        at its first column plus multiples of all strides (the same numbers, a test). Of a rollout of
        T = 24 steps a history's 50 frames are in up to 24 histories; this embeds each once per epoch's
        minibatch and convolves each column once per layer."""
        if self.gru is not None:
            raise ValueError("forward_worlds runs the Conv1d encoder over whole worlds: the GRU encoder has no such form")
        columns = histories.frames.shape[1]
        embedded = self.embed(histories.frames)  # (W, columns, E)
        before_cut = torch.arange(columns, device=embedded.device) < histories.cuts[:, :, None]  # (K, W, columns)
        x = torch.where(before_cut[..., None], self.embed(histories.zero), embedded)  # (K, W, columns, E)
        x = x.flatten(0, 1).transpose(1, 2)
        dilation = 1
        for layer in self.conv:
            if isinstance(layer, nn.Conv1d):
                x = nn.functional.conv1d(x, layer.weight, layer.bias, dilation=dilation)
                dilation *= layer.stride[0]
            else:
                x = layer(x)
        steps, worlds = histories.episodes.shape
        positions = (torch.arange(steps, device=x.device)[:, None]
                     + dilation * torch.arange(self.conv_positions, device=x.device))  # (T, P)
        sequence = histories.episodes * worlds + torch.arange(worlds, device=x.device)  # (T, W): row of (K * W)
        features = x.transpose(1, 2)[sequence[:, :, None], positions[:, None, :]]  # (T, W, P, channels)
        latent = self.project(features.transpose(2, 3).flatten(2).flatten(0, 1))  # Conv1d's (channels, P) order
        newest = histories.frames[:, histories.history_length - 1:].transpose(0, 1).flatten(0, 1)
        return self.head(latent, newest)

    def distribution(self, history: torch.Tensor | IndexedHistories | WorldHistories) -> Normal:
        if isinstance(history, WorldHistories):
            mean = self.forward_worlds(history)
        elif isinstance(history, IndexedHistories):
            mean = self.forward_indexed(history)
        else:
            mean = self(history)
        mean = mean.float()
        return Normal(mean, self.log_std.exp().expand_as(mean), validate_args=False)

    @property
    def action_std(self) -> torch.Tensor:
        return self.log_std.exp()


class StudentActorCritic(nn.Module):
    """N-P3O's policy in `adapt`: the student (the actor, on its history) and a value critic MLP on the
    privileged state; the interface of `ActorCritic`."""

    def __init__(self, student: Student, num_critic_obs: int, critic_hidden: tuple[int, ...]):
        super().__init__()
        self.student = student
        self.critic = mlp(num_critic_obs, critic_hidden, 1)

    def distribution(self, history: torch.Tensor) -> Normal:
        return self.student.distribution(history)

    def evaluate(self, critic_obs: torch.Tensor) -> torch.Tensor:
        return self.critic(critic_obs).squeeze(-1).float()

    @property
    def action_std(self) -> torch.Tensor:
        return self.student.action_std


def build_student(cfg: StageConfig, frame_dim: int, history_length: int,
                  num_actions: int) -> tuple[Student, nn.Module]:
    """The student and its normalizer of frames (applied to each frame of a history)."""
    student = Student(frame_dim, history_length, num_actions, cfg.student)
    normalizer = EmpiricalNormalization(frame_dim) if cfg.student.normalize_frames else nn.Identity()
    return student, normalizer
