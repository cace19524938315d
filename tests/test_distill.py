"""Stage 3, the student by DAgger: the Conv1d encoder's time axis, the teacher's labels, beta-mixing,
the aggregation buffer, the teacher's checks, and a short CPU run that checkpoints, resumes, evaluates
under noisy perception and exports."""

from __future__ import annotations

import json

import numpy as np
import onnxruntime
import pytest
import torch
from deploy_recording import CHASE
from torch import nn

from warpkick.common import exported
from warpkick.common import policy as policies
from warpkick.common.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from warpkick.common.exported import load_exported
from warpkick.common.inherit import inherit
from warpkick.common.modules import Student, conv_receptive_fields
from warpkick.config import StageConfig, StudentConfig
from warpkick.eval.__main__ import main as eval_main
from warpkick.kernels import observations
from warpkick.learn import algorithms, teacher
from warpkick.learn.__main__ import main as cli_main
from warpkick.learn.__main__ import parse_config
from warpkick.learn.algorithms import EnvStep
from warpkick.learn.algorithms.dagger import DAgger, beta_at, imitation_loss, joint_weights
from warpkick.learn.runner import Runner
from warpkick.learn.storage import HistoryBuffer
from warpkick.sim import t1
from warpkick.sim.env import StrikerEnv
from warpkick.stages import default_config, stage
from warpkick.tools.card import write_card

H, F = observations.HISTORY_LENGTH, observations.STUDENT_DIM


# --- the student network ---------------------------------------------------------------------------

def test_an_impulse_at_frame_k_moves_only_the_positions_whose_receptive_field_holds_k():
    cfg = StudentConfig()
    fields = conv_receptive_fields(H, cfg.conv_kernels, cfg.conv_strides)
    assert [(f.start, f.stop - 1) for f in fields] == [(0, 33), (8, 41), (16, 49)]  # the config's docstring
    torch.manual_seed(0)
    student = Student(F, H, 23, cfg).eval()
    base = torch.randn(1, H, F)
    with torch.no_grad():
        latent = student.encode_time(base)
        assert latent.shape == (1, cfg.conv_channels[-1], len(fields))
        for k in (0, 5, 12, 20, 33, 40, 49):
            impulse = base.clone()
            impulse[0, k] += 3.0
            moved = (student.encode_time(impulse) - latent).abs().amax(dim=1)[0]
            for p, field in enumerate(fields):
                if k in field:
                    assert moved[p] > 1e-3, (k, p)
                else:
                    assert moved[p] == 0.0, (k, p)  # a reshape in place of the transpose mixes frames here
        # the history is oldest first: the MLP reads the last frame, reversing time changes the action
        newest = base.clone()
        newest[0, -1] += 3.0
        assert (student(newest) - student(base)).abs().max() > 1e-3
        assert (student(base.flip(1)) - student(base)).abs().max() > 1e-3


def test_conv_layers_that_leave_frames_out_are_refused():
    with pytest.raises(ValueError, match=r"never see frames \[48, 49\] of the 50"):
        Student(F, H, 23, StudentConfig(conv_channels=(8,), conv_kernels=(4,), conv_strides=(4,)))
    with pytest.raises(ValueError, match="needs 6 positions, its input has 5"):
        Student(F, 5, 23, StudentConfig())


def test_the_gru_students_frame_by_frame_states_equal_its_whole_history_outputs():
    """The GRU encoder run as a robot could run it, one frame at a time with its state carried (GRU cells
    with the GRU's weights, layer on layer), gives the states the whole-history pass gives after each
    frame, and the actions from the last one: the history is read oldest first, from a zero state."""
    cfg = StudentConfig(encoder="gru", gru_hidden=16, gru_layers=2)
    torch.manual_seed(0)
    student = Student(F, H, 23, cfg).eval()
    cells = [nn.GRUCell(cfg.frame_embedding if layer == 0 else cfg.gru_hidden, cfg.gru_hidden)
             for layer in range(cfg.gru_layers)]
    for layer, cell in enumerate(cells):
        cell.load_state_dict({name: getattr(student.gru, f"{name}_l{layer}") for name in
                              ("weight_ih", "weight_hh", "bias_ih", "bias_hh")})
    history = torch.randn(3, H, F)
    with torch.no_grad():
        states = [torch.zeros(3, cfg.gru_hidden) for _ in cells]
        after_each_frame = []
        for frame in student.embed(history).unbind(1):
            for layer, cell in enumerate(cells):
                states[layer] = frame = cell(frame, states[layer])
            after_each_frame.append(frame)
        torch.testing.assert_close(student.encode_time(history), torch.stack(after_each_frame, dim=2))
        actions = student.mlp(torch.cat([student.project(states[-1]), history[:, -1]], dim=-1))
        torch.testing.assert_close(student(history), actions)
        assert (student(history.flip(1)) - actions).abs().max() > 1e-3


@pytest.mark.parametrize("layers", [{}, {"conv_kernels": (5, 4), "conv_strides": (3, 2), "conv_channels": (16, 8)},
                                    {"conv_kernels": (5, 2, 2), "conv_strides": (5, 2, 1), "conv_channels": (8, 8, 8)}],
                         ids=["default", "overlapping", "stride-sized"])
def test_the_conv_layers_as_matrix_products_give_cudnns_numbers_and_gradients_and_deploy_builds_conv1d(layers):
    torch.manual_seed(0)
    conv = Student(F, H, 23, StudentConfig(**layers))
    matmul = Student(F, H, 23, StudentConfig(conv_matmul=True, **layers))
    matmul.load_state_dict(conv.state_dict())  # the same parameters: checkpoints move between the two
    history = torch.randn(64, H, F)
    torch.testing.assert_close(matmul.encode_time(history), conv.encode_time(history), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(matmul(history), conv(history), rtol=1e-5, atol=1e-6)
    grads = []
    for student in (conv, matmul):
        student(history).square().sum().backward()
        grads.append({name: p.grad for name, p in student.named_parameters() if p.grad is not None})
    assert grads[0].keys() == grads[1].keys() and "conv.0.weight" in grads[1]
    for name in grads[0]:
        torch.testing.assert_close(grads[1][name], grads[0][name], rtol=1e-4, atol=1e-5)
    cfg = StageConfig()
    cfg.student = StudentConfig(conv_matmul=True, **layers)
    ckpt = {"config": cfg.to_dict(), "policy": conv.state_dict(),
            "networks": {"actor": {"input_shape": [H, F], "output_shape": [23]}}}
    deployed = policies.actor_network(ckpt, policies.PolicyKind("history"))
    assert not deployed.conv_matmul and type(deployed.conv[0]) is nn.Conv1d
    assert type(matmul.conv[0]).__name__ == "TimeMajorConv1d"
    torch.testing.assert_close(deployed(history), conv(history))


def test_an_unknown_encoder_is_refused_with_the_ones_there_are():
    with pytest.raises(ValueError, match="student.encoder 'lstm' is not one this code builds: give 'conv' or 'gru'"):
        Student(F, H, 23, StudentConfig(encoder="lstm"))
    cfg = student_config()
    cfg.student.encoder, cfg.student.gru_layers = "lstm", 0
    problems = DAgger.config_problems(cfg)
    assert any("student.encoder must be 'conv'" in p for p in problems)
    assert any("student.gru_hidden and student.gru_layers must be >= 1" in p for p in problems)


# --- DAgger's pieces --------------------------------------------------------------------------------

def test_beta_anneals_linearly_then_stays():
    cfg = default_config("distill", "cuda").dagger
    cfg.beta_start, cfg.beta_end, cfg.beta_anneal_iterations = 1.0, 0.2, 4
    assert [beta_at(cfg, u) for u in range(6)] == pytest.approx([1.0, 0.8, 0.6, 0.4, 0.2, 0.2])
    cfg.beta_anneal_iterations = 0
    assert beta_at(cfg, 0) == 0.2


def test_joint_group_weights_scale_each_groups_error_and_keep_the_plain_mse_at_equal_weights():
    head = [t1.JOINT_NAMES.index(n) for n in t1.JOINT_GROUPS["head"]]
    w = joint_weights({"head": 0.0}, torch.device("cpu"))
    assert w[head].eq(0).all() and w.mean().item() == pytest.approx(1.0)
    labels, mean = torch.zeros(8, 23), torch.randn(8, 23)
    dist = torch.distributions.Normal(mean, torch.ones(23))
    equal = joint_weights({}, torch.device("cpu"))
    assert imitation_loss("mse", dist, labels, equal).item() == pytest.approx(mean.square().mean().item())
    mean_without_head = mean.clone()
    mean_without_head[:, head] = 0.0
    moved = torch.distributions.Normal(mean_without_head, torch.ones(23))
    # with the head weighted 0 its error costs nothing
    assert imitation_loss("mse", dist, labels, w).item() == pytest.approx(imitation_loss("mse", moved, labels, w).item())
    with pytest.raises(ValueError, match="gives every joint weight 0"):
        joint_weights(dict.fromkeys(t1.JOINT_GROUPS, 0.0), torch.device("cpu"))


def test_the_buffer_keeps_the_newest_samples_and_draws_each_once_per_pass():
    # 2 worlds, histories of 3 frames; 5 samples round down to 2 steps of both worlds (4 samples)
    buffer = HistoryBuffer(5, 2, 3, 1, {"y": ()}, torch.device("cpu"))
    no_start = torch.zeros(2, dtype=torch.bool)
    for step in range(4):
        ids = torch.tensor([2.0 * step, 2.0 * step + 1])
        buffer.add(ids[:, None, None].expand(2, 3, 1), no_start, y=ids)
    assert buffer.size == 4
    torch.manual_seed(0)
    batches = list(buffer.minibatches(("y",), 2, 6))  # 12 draws = 3 passes over the 4 held samples (4 .. 7)
    drawn = torch.cat([b["y"] for b in batches])
    for p in range(3):
        assert sorted(drawn[4 * p:4 * p + 4].tolist()) == [4, 5, 6, 7]
    history = torch.cat([b["history"][:, -1, 0] for b in batches])
    assert torch.equal(history, drawn)  # the fields stay aligned with the histories' newest frames
    counts = torch.zeros(8)
    for _ in range(4000):
        counts[next(buffer.minibatches(("y",), 1, 1))["y"].long()] += 1
    assert counts[:4].sum() == 0 and (counts[4:] - 1000).abs().max() < 110  # 4 sigma of Binomial(4000, 0.25)
    with pytest.raises(ValueError, match="must give every field"):
        buffer.add(torch.zeros(2, 3, 1), no_start)
    with pytest.raises(ValueError, match="does not hold one step of 2 worlds"):
        HistoryBuffer(1, 2, 3, 1, {}, torch.device("cpu"))


def student_config(nworld: int = 4, **dagger) -> StageConfig:
    """A distill run's config with the shipped chase teacher, as `--teacher` makes it, on nominal dynamics."""
    cfg = inherit(default_config("distill", "cpu", smoke=True), CHASE, load_checkpoint(CHASE))
    cfg.sim.nworld, cfg.sim.device = nworld, "cpu"
    cfg.randomization.enabled = False
    cfg.runner.steps_per_env = 8
    cfg.dagger.buffer_size, cfg.dagger.mini_batch_size, cfg.dagger.num_mini_batches = 256, 32, 2
    for k, v in dagger.items():
        setattr(cfg.dagger, k, v)
    return cfg


def build_dagger(cfg: StageConfig, env: StrikerEnv) -> DAgger:
    torch.manual_seed(0)
    return algorithms.build(cfg, stage("distill"), StrikerEnv.observation_shapes, env.num_actions, env.nworld,
                            env.torch_device)


def step(env: StrikerEnv, algorithm, actions: torch.Tensor) -> None:
    _, reward, done, time_out = env.step(actions)
    algorithm.process_env_step(EnvStep(env.observations, reward, done, time_out))


class ScriptedTeacher(nn.Module):
    """A teacher whose action is a known function of what it reads: 0.3 x its first 23 entries."""

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return 0.3 * obs[:, :23]


def imitation_after(updates: int, sees_the_teachers_input: bool) -> tuple[float, float]:
    """DAgger's student (beta 0: it drives) trained `updates` updates on random histories, labelled by
    `ScriptedTeacher` on the newest frame of each (or, without `sees_the_teachers_input`, on an input the
    student never sees); the held-out action MSE before and after."""
    envs, steps = 32, 8
    cfg = student_config(envs, beta_start=0.0, beta_end=0.0, buffer_size=2048, mini_batch_size=128,
                         num_mini_batches=8, loss="mse")
    torch.manual_seed(0)
    dagger = algorithms.build(cfg, stage("distill"), StrikerEnv.observation_shapes, 23, envs, torch.device("cpu"))
    dagger.teacher = ScriptedTeacher()  # in place of the chase teacher the config names
    frames = torch.Generator().manual_seed(1)

    def observe(n: int) -> dict[str, torch.Tensor]:
        history = torch.randn(n, H, F, generator=frames)
        return {"history": history, "teacher": history[:, -1] if sees_the_teachers_input else torch.randn(
            n, F, generator=frames)}

    held_out = observe(512)

    def mse() -> float:
        with torch.no_grad():
            actions = dagger.student(dagger.normalizer(held_out["history"]))
            return (actions - ScriptedTeacher()(held_out["teacher"])).square().mean().item()

    before, no, zero = mse(), torch.zeros(envs, dtype=torch.bool), torch.zeros(envs)
    for _ in range(updates):
        for _ in range(steps):
            obs = observe(envs)
            dagger.act(obs)
            dagger.process_env_step(EnvStep(obs, zero, no, no))
        dagger.compute_returns(obs)
        stats = dagger.update()
        assert stats.finite
    return before, mse()


def test_the_student_learns_to_imitate_a_scripted_teacher_within_a_few_cpu_updates():
    """The labels' variance (0.09) is what a student that ignores its input pays; in 8 updates it
    reaches a tenth of its first error (about 0.1) and below 5 % of that variance (about 0.0015 on a
    CPU, torch's own arithmetic: no physics). A teacher acting on what the student never sees stays
    unlearnable: the same updates leave the error near the labels' variance."""
    label_variance = 0.3 ** 2
    before, after = imitation_after(8, sees_the_teachers_input=True)
    print(f"held-out action MSE {before:.4f} -> {after:.4f}")
    assert after < 0.1 * before and after < 0.05 * label_variance
    _, blind = imitation_after(8, sees_the_teachers_input=False)
    assert blind > 0.5 * label_variance


def test_each_step_draws_the_mixture_at_the_beta_the_anneal_has_reached():
    """beta lives on the device (where a captured rollout step reads it), set from the anneal at every step:
    a step's teacher-acted worlds are torch.rand(N) < beta as the anneal has it then, drawn before the step."""
    cfg = student_config(256, beta_start=1.0, beta_end=0.0, beta_anneal_iterations=4)
    dagger = algorithms.build(cfg, stage("distill"), StrikerEnv.observation_shapes, 23, 256, torch.device("cpu"))
    shapes, no, zero = StrikerEnv.observation_shapes, torch.zeros(256, dtype=torch.bool), torch.zeros(256)
    obs = {g: torch.randn(256, *shapes[g]) for g in ("history", "teacher")}
    for t, anneal in enumerate((0, 1, 3, 2, 4)):  # beta 1, 0.75, 0.25, 0.5, 0
        dagger.anneal_updates = anneal
        torch.manual_seed(t)
        dagger.act(obs)
        dagger.process_env_step(EnvStep(obs, zero, no, no))
        torch.manual_seed(t)
        assert torch.equal(dagger.storage["teacher_acted"][t].bool(), torch.rand(256) < beta_at(cfg.dagger, anneal))
    state = torch.get_rng_state()  # the draw is made before the step a graph captures, which draws nothing
    acted = dagger._act({**obs, "uniform": torch.linspace(0, 0.99, 256)})
    assert torch.equal(torch.get_rng_state(), state) and int(acted["teacher_acted"].sum()) == 0  # beta 0 now


def test_the_labels_are_the_teachers_actions_on_the_states_the_mixture_visits():
    cfg = student_config(beta_start=0.5, beta_end=0.5)
    env = StrikerEnv(cfg)
    env.reset()
    dagger = build_dagger(cfg, env)
    assert isinstance(dagger, algorithms.Algorithm) and dagger.teacher_identity["stage"] == "chase"
    chase = policies.load_policy(CHASE)  # the teacher, loaded on its own
    expected_labels, expected_histories, teacher_acted = [], [], []
    for _ in range(cfg.runner.steps_per_env):
        expected_labels.append(chase(env.observations["teacher"]).clamp(-cfg.control.action_clip, cfg.control.action_clip))
        expected_histories.append(env.observations["history"].clone())
        actions = dagger.act(env.observations)
        student = dagger.student(dagger.normalizer(env.observations["history"])).detach()
        from_teacher = (actions == expected_labels[-1]).all(-1)
        assert torch.equal(actions[~from_teacher], student[~from_teacher])  # each world applies one of the two
        teacher_acted.append(from_teacher)
        step(env, dagger, actions)
    acted = torch.stack(teacher_acted)
    assert 0 < acted.float().mean() < 1  # beta 0.5 mixes both
    torch.testing.assert_close(dagger.storage["labels"], torch.stack(expected_labels), rtol=0, atol=0)
    torch.testing.assert_close(dagger.storage["teacher_acted"], acted.float())
    # the buffer holds every visited state, its history as the student saw it, with the teacher's label
    assert dagger.buffer.size == cfg.runner.steps_per_env * cfg.sim.nworld
    held = dagger.buffer.held(("labels",))
    torch.testing.assert_close(held["labels"], torch.cat(expected_labels), rtol=0, atol=0)
    torch.testing.assert_close(held["history"], torch.cat(expected_histories), rtol=0, atol=0)
    stats = dagger.update()
    logged = stats.logged()
    assert stats.finite and logged["dagger/beta"] == 0.5 and logged["loss/imitation"] > 0
    assert set(logged) >= {f"dagger/action_mse/{g}" for g in ("legs", "waist", "arms", "head")}
    assert dagger.storage.step == 0 and dagger.updates == 1


def test_beta_1_reproduces_the_teachers_rollout_exactly():
    cfg = student_config(beta_start=1.0, beta_end=1.0)
    chase = policies.load_policy(CHASE)
    by_teacher, by_dagger = StrikerEnv(cfg), StrikerEnv(cfg)
    by_teacher.reset()
    by_dagger.reset()
    dagger = build_dagger(cfg, by_dagger)
    for _ in range(cfg.runner.steps_per_env):
        by_teacher.step(chase(by_teacher.observations["teacher"]))
        step(by_dagger, dagger, dagger.act(by_dagger.observations))
        for name in ("qpos", "qvel"):
            assert torch.equal(by_teacher.physics[name], by_dagger.physics[name])
    assert dagger.update().logged()["dagger/teacher_fraction"] == 1.0


# --- the teacher's checks ---------------------------------------------------------------------------

def test_a_teacher_of_the_wrong_stage_shape_or_control_is_refused(tmp_path):
    cfg = student_config()
    ckpt = load_checkpoint(CHASE)
    save_checkpoint(tmp_path / "distill.pt", {**ckpt, "stage": "distill"})
    with pytest.raises(CheckpointError, match="'distill' checkpoint; the distill stage's teacher is a 'chase' or 'kick'"):
        inherit(default_config("distill", "cpu", smoke=True), tmp_path / "distill.pt", load_checkpoint(tmp_path / "distill.pt"))
    cfg.dagger.teacher = str(tmp_path / "distill.pt")
    with pytest.raises(CheckpointError, match="needs one from stage 'chase' or 'kick'"):
        teacher.load(cfg, stage("distill"))
    ckpt["networks"]["actor"]["input_shape"] = [91]
    save_checkpoint(tmp_path / "shape.pt", ckpt)
    cfg.dagger.teacher = str(tmp_path / "shape.pt")
    with pytest.raises(CheckpointError, match="has num_obs = 91, but the distill stage's teacher needs 101"):
        teacher.load(cfg, stage("distill"))
    cfg.dagger.teacher = str(CHASE)
    cfg.sim.substeps = 10
    with pytest.raises(CheckpointError, match=r"trained with sim.substeps 4 \(this run: 10\).*leave them to --teacher"):
        teacher.load(cfg, stage("distill"))
    cfg.sim.substeps, cfg.dagger.task = 4, "kick"
    with pytest.raises(CheckpointError, match="is a 'chase' teacher, but dagger.task is 'kick'"):
        teacher.load(cfg, stage("distill"))
    with pytest.raises(ValueError, match="--stage distill learns from a teacher: give --teacher CKPT"):
        parse_config(["--stage", "distill", "--device", "cpu", "--smoke"])
    with pytest.raises(ValueError, match="stage 'chase' learns by itself: leave --teacher out"):
        Runner(parse_config(["--stage", "chase", "--device", "cpu", "--smoke", "--teacher", str(CHASE)]))


def test_the_student_starts_with_its_teachers_std_the_one_adapt_samples_at():
    cfg = parse_config(["--stage", "distill", "--device", "cpu", "--smoke", "--teacher", str(CHASE), "--nworld", "4"])
    chase_std = load_checkpoint(CHASE)["policy"]["log_std"].exp()
    dims, cpu = StrikerEnv.observation_shapes, torch.device("cpu")
    dagger = algorithms.build(cfg, stage("distill"), dims, 23, 4, cpu)
    torch.testing.assert_close(dagger.student.action_std, chase_std)
    assert not torch.allclose(chase_std, torch.full((23,), cfg.student.init_noise_std))  # per joint, the teacher's
    cfg.dagger.copy_teacher_std = False
    dagger = algorithms.build(cfg, stage("distill"), dims, 23, 4, cpu)
    torch.testing.assert_close(dagger.student.action_std, torch.full((23,), cfg.student.init_noise_std))


def test_teacher_sets_the_runs_task_and_control_and_the_command_line_still_overrides():
    cfg = parse_config(["--stage", "distill", "--device", "cpu", "--smoke", "--teacher", str(CHASE), "--nworld", "8",
                        "--task.episode-length-s", "7"])
    chase = load_checkpoint(CHASE)["config"]
    assert (cfg.sim.dt, cfg.sim.substeps, cfg.control.delay_substeps) == (0.005, 4, (0, 3))
    assert cfg.task.robot_annulus == tuple(chase["task"]["robot_annulus"]) and cfg.task.episode_length_s == 7
    assert cfg.sim.nworld == 8 and cfg.dagger.teacher == str(CHASE) and cfg.dagger.task == "chase"


# --- a run on the CPU: checkpoint, resume, evaluation, export ----------------------------------------

SMALL = ["--device", "cpu", "--smoke", "--nworld", "4", "--iterations", "2", "--runner.steps-per-env", "8",
         "--runner.save-interval", "1", "--dagger.buffer-size", "96", "--dagger.mini-batch-size", "32",
         "--dagger.num-mini-batches", "2", "--dagger.beta-anneal-iterations", "2"]


@pytest.fixture(scope="module")
def distill_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("distill")
    assert cli_main(["--stage", "distill", "--teacher", str(CHASE), *SMALL, "--runner.log-dir", str(tmp),
                     "--runner.run-name", "student"]) == 0
    return tmp, tmp / "student" / "checkpoint.pt"


@pytest.fixture(scope="module")
def gru_distill_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("distill-gru")
    assert cli_main(["--stage", "distill", "--teacher", str(CHASE), *SMALL, "--student.encoder", "gru",
                     "--student.gru-hidden", "16", "--runner.log-dir", str(tmp), "--runner.run-name", "student"]) == 0
    return tmp, tmp / "student" / "checkpoint.pt"


def test_a_distill_run_with_world_batches_learns_from_windows_of_whole_worlds(tmp_path, monkeypatch, capsys):
    shapes = []
    forward_worlds = Student.forward_worlds
    monkeypatch.setattr(Student, "forward_worlds", lambda self, h: shapes.append(h.frames.shape) or forward_worlds(self, h))
    args = ["--stage", "distill", "--teacher", str(CHASE), *SMALL, "--student.world-batches", "--runner.log-dir",
            str(tmp_path)]
    assert cli_main([*args, "--runner.run-name", "w"]) == 0
    ckpt = load_checkpoint(tmp_path / "w" / "checkpoint.pt")
    assert ckpt["config"]["student"]["world_batches"] and ckpt["iteration"] == 2
    # 2 updates x 2 minibatches of 32 // 8 = 4 windows of 8 steps, each its 49 + 8 columns
    assert shapes == [(4, observations.HISTORY_LENGTH - 1 + 8, observations.STUDENT_DIM)] * 4
    assert cli_main([*args, "--runner.run-name", "b", "--dagger.buffer-size", "100"]) == 2
    assert "a multiple of nworld x 8 = 32" in capsys.readouterr().err


def test_a_short_distill_run_writes_a_checkpoint_and_logs(distill_run):
    tmp, path = distill_run
    ckpt = load_checkpoint(path)
    assert ckpt["stage"] == "distill" and ckpt["iteration"] == 2 and ckpt["dagger_updates"] == 2
    assert ckpt["networks"]["actor"]["input"] == "history" and ckpt["networks"]["actor"]["input_shape"] == [H, F]
    assert "shapes" not in ckpt and ckpt["normalizer"]["mean"].shape == (F,)
    assert ckpt["teacher"]["stage"] == "chase" and ckpt["teacher"]["sha256"] == policies.file_sha256(CHASE)
    assert ckpt["config"]["sim"]["substeps"] == 4  # the teacher's control
    rows = [json.loads(line) for line in (tmp / "student" / "metrics.jsonl").read_text().splitlines()]
    assert [r["dagger/beta"] for r in rows] == [1.0, 0.5] and all(r["loss/imitation"] > 0 for r in rows)
    assert {"dagger/action_mse/legs", "dagger/action_mse/arms", "train/mean_step_reward"} <= set(rows[-1])
    assert any(p.name.startswith("events.out.tfevents") for p in (tmp / "student").iterdir())


def test_the_distill_run_resumes_with_its_optimizer_schedule_and_teacher(distill_run, tmp_path):
    tmp, path = distill_run
    ckpt = load_checkpoint(path)
    runner = Runner(parse_config(["--stage", "distill", "--resume", str(path), "--iterations", "3",
                                  "--runner.log-dir", str(tmp), "--runner.run-name", "resumed", "--device", "cpu"]))
    assert runner.iteration == 2 and runner.algorithm.updates == 2 and runner.algorithm.beta == 0.0
    for k, state in ckpt["optimizer"]["state"].items():
        torch.testing.assert_close(runner.algorithm.optimizer.state_dict()["state"][k]["exp_avg"], state["exp_avg"])
    torch.testing.assert_close(runner.algorithm.normalizer.mean, ckpt["normalizer"]["mean"])
    resumed = runner.learn()
    assert load_checkpoint(resumed)["iteration"] == 3 and load_checkpoint(path)["iteration"] == 2
    other = load_checkpoint(CHASE)
    save_checkpoint(tmp_path / "other.pt", {**other, "iteration": other["iteration"] + 1})
    with pytest.raises(CheckpointError, match="resume with its own teacher"):
        Runner(parse_config(["--stage", "distill", "--resume", str(path), "--iterations", "3", "--teacher",
                             str(tmp_path / "other.pt"), "--runner.log-dir", str(tmp_path), "--device", "cpu"]))


def test_the_student_is_evaluated_under_noisy_perception_on_its_teachers_trials(distill_run, tmp_path, capsys):
    _, path = distill_run
    base = ["--protocol", "chase", "--trials", "2", "--episode-s", "0.2", "--device", "cpu"]
    assert eval_main(["--checkpoint", str(path), *base, "--out", str(tmp_path / "s")]) == 2
    assert "pass --noisy-perception" in capsys.readouterr().err
    assert eval_main(["--checkpoint", str(CHASE), "--noisy-perception", *base, "--out", str(tmp_path / "s")]) == 2
    assert "--noisy-perception needs a student checkpoint" in capsys.readouterr().err
    # the student under noisy perception beside its teacher on the true state, on the same trials
    assert eval_main(["--checkpoint", str(path), "--noisy-perception", "--compare", str(CHASE), *base,
                      "--out", str(tmp_path / "s")]) == 0
    student = json.loads((tmp_path / "s" / "metrics.json").read_text())
    chase = json.loads((tmp_path / "s" / "metrics-checkpoint-1.json").read_text())
    assert student["stage"] == "distill" and student["config"]["noisy_perception"] and chase["stage"] == "chase"
    assert student["overall"]["trials"] == chase["overall"]["trials"] == 2
    summary = (tmp_path / "s" / "summary.md").read_text()
    assert "noisy perception on for the students, off for the teachers" in summary
    assert "student/checkpoint.pt (distill, noisy perception) |" in summary and "(chase) |" in summary
    card = write_card(path.parent, tmp_path / "card", eval_dirs=[tmp_path / "s"]).read_text()
    assert "--protocol chase --episode-s 0.2 --trials 2 --seed 0 --noisy-perception" in card
    assert "| loss/imitation |" in card and "| dagger/action_mse/legs |" in card
    assert f"--dagger.teacher {CHASE}" in card  # the reproduce line names the teacher


def test_a_gru_student_distills_and_its_checkpoint_records_its_encoder(gru_distill_run):
    tmp, path = gru_distill_run
    ckpt = load_checkpoint(path)
    assert ckpt["networks"]["actor"]["encoder"] == {"kind": "gru", "frame_embedding": 32, "gru_hidden": 16,
                                                    "gru_layers": 1, "latent_dim": 64}
    assert ckpt["config"]["student"]["encoder"] == "gru" and "gru.weight_hh_l0" in ckpt["policy"]
    rows = [json.loads(line) for line in (tmp / "student" / "metrics.jsonl").read_text().splitlines()]
    assert len(rows) == 2 and all(r["loss/imitation"] > 0 for r in rows)
    assert policies.load_policy(path).module.network.gru.hidden_size == 16


@pytest.mark.parametrize("run", ["distill_run", "gru_distill_run"])
def test_the_student_exports_to_torchscript_and_onnx_that_equal_torch(run, request, tmp_path):
    _, path = request.getfixturevalue(run)
    policy = policies.load_policy(path)
    assert policy.metadata.input_name == "history" and policy.metadata.input_shape == (H, F)
    paths = policies.export(policy, tmp_path)
    histories = torch.randn(16, H, F)
    with torch.no_grad():
        expected = policy.module(histories).numpy()
    scripted, _ = exported.load_torchscript(paths["torchscript"], ())
    session = onnxruntime.InferenceSession(str(paths["onnx"]), providers=["CPUExecutionProvider"])
    with torch.no_grad():
        np.testing.assert_allclose(scripted(histories).numpy(), expected, atol=1e-5)
    np.testing.assert_allclose(session.run(None, {"history": histories.numpy()})[0], expected, atol=1e-5)
    runtime = load_exported(paths["onnx"])
    assert runtime.metadata.stage == "distill"
    np.testing.assert_allclose(runtime(histories[0].numpy()), expected[0], atol=1e-5)


@pytest.mark.parametrize("clip", [True, False])
def test_labels_are_clipped_as_the_env_clips_actions_and_beta_waits_for_the_students_error(clip):
    cfg = student_config(beta_start=1.0, beta_end=0.0, beta_anneal_iterations=4, beta_hold_error=1e-12,
                         clip_labels=clip)
    env = StrikerEnv(cfg)
    env.reset()
    dagger = build_dagger(cfg, env)
    assert dagger.action_clip == (cfg.control.action_clip if clip else None)
    if clip:
        dagger.action_clip = 0.05  # well inside the teacher's actions (the teacher fixes the env's own clip)
    for _ in range(cfg.runner.steps_per_env):
        step(env, dagger, dagger.act(env.observations))
    labels = dagger.storage["labels"]
    assert (labels.abs().amax() <= 0.05 + 1e-7) == clip
    dagger.update()
    # the student's error is far above 1e-12: the anneal holds beta where it started
    assert dagger.updates == 1 and dagger.anneal_updates == 0 and dagger.beta == 1.0


def test_the_kick_student_curves_put_each_joint_groups_error_beside_the_arms(tmp_path, capsys):
    from benchmarks.kick_student import main as curves_main

    def write(name, head_mse):
        rows = [{"iteration": i, "env_steps": 100 * i, "loss/imitation": 0.1 / i, "dagger/action_mse/head": head_mse,
                 "dagger/beta": max(0.0, 1 - i / 5)} for i in range(1, 11)]
        path = tmp_path / f"{name}.jsonl"
        path.write_text("\n".join(json.dumps(r) for r in rows) + "\n")
        return str(path)

    out = tmp_path / "out"
    assert curves_main(["--out", str(out), "--run", "a", write("a", 0.2), "--run", "b", write("b", 0.1),
                        "--window", "500"]) == 0
    curves = json.loads((out / "curves.json").read_text())
    assert curves["window_env_steps"] == 500 and set(curves["runs"]) == {"a", "b"}
    assert curves["runs"]["b"]["head MSE"] == [[500.0, 1000.0], [0.1, 0.1]]
    assert curves["runs"]["a"]["beta"][1] == pytest.approx([0.4, 0.0])  # iterations 1-5, then 6-10
    assert "legs MSE" not in capsys.readouterr().out  # a run prints only the panels it logs
    assert (out / "curves.png").stat().st_size > 0
