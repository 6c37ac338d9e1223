"""Training with HINT: the prior columns of a rendered batch active in the forward pass."""

import numpy as np
import pytest
import torch
from tiny_policies import act_batch, build_act, build_pi05, no_hooks, pi05_batch

from hint.injection.adapters.act import ACTInjector
from hint.injection.adapters.pi05 import PI05Injector


def _train_step(policy, injector, batch, prior_cols):
    policy.train()
    opt = torch.optim.AdamW([p for p in policy.parameters() if p.requires_grad], lr=1e-3)
    torch.manual_seed(0)
    plain, _ = policy.forward(batch)
    with injector.reading_batches():
        torch.manual_seed(0)
        loss, _ = policy.forward({**batch, **prior_cols})
        applied = dict(injector.applied)
        opt.zero_grad()
        loss.backward()
        grads = [p.grad for p in policy.parameters() if p.requires_grad]
        opt.step()
    assert no_hooks(policy) and "forward" not in vars(policy)
    return plain, loss, applied, grads


def test_act_training_step_with_batch_priors():
    policy = build_act()
    batch = act_batch(policy, batch_size=2)
    inj = ACTInjector(policy)
    prior = torch.zeros(2, inj.tokens_per_view)
    prior[:, :3] = 1.0
    plain, loss, applied, grads = _train_step(
        policy, inj, batch, {"hint.prior.global": prior, "hint.prior.left_wrist": 0 * prior}
    )
    assert torch.isfinite(loss) and loss != plain  # the prior changed the forward
    assert applied == {"act.decoder.1.cross_attn": 1, "act.decoder.2.cross_attn": 1}
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
    assert sum(float(g.abs().sum()) for g in grads) > 0


def test_pi05_training_step_with_batch_priors():
    policy = build_pi05()
    batch = pi05_batch(policy, batch_size=2)
    inj = PI05Injector(policy, vision_layers=[2], decoder_layers=[3])
    prior = np.zeros((2, 256), np.float32)
    prior[:, 17:20] = 1.0
    plain, loss, applied, grads = _train_step(
        policy, inj, batch, {"hint.prior.right_wrist": torch.from_numpy(prior)}
    )
    assert torch.isfinite(loss) and loss != plain
    assert applied == {"pi05.siglip.2": 1, "pi05.joint.3": 1}
    assert all(g is None or torch.isfinite(g).all() for g in grads)
    vision_q = policy.model.paligemma_with_expert.paligemma.model.vision_tower.vision_model
    assert vision_q.encoder.layers[0].self_attn.q_proj.weight.grad.abs().sum() > 0


def test_wall_x_training_step_with_batch_priors(wall_x_checkpoint):
    from tiny_policies import build_wall_x, wall_x_batch

    from hint.injection.adapters.wall_x import WallXInjector
    from hint.injection.train import InjectionOptions, attach

    policy = build_wall_x(wall_x_checkpoint)  # a fresh copy: this test trains it
    batch = wall_x_batch(policy, batch_size=2)
    opts = InjectionOptions(vision_layers=(1,), decoder_layers=(3,))
    inj = attach(policy, opts)
    assert isinstance(inj, WallXInjector)
    prior = np.zeros((2, inj.tokens_per_view), np.float32)
    prior[:, 40:44] = 1.0
    prior[1] = 0.0  # sample 1 not routed
    plain, loss, applied, grads = _train_step(
        policy, inj, batch, {"hint.prior.left_wrist": torch.from_numpy(prior)}
    )
    assert torch.isfinite(loss) and loss != plain
    assert applied == {"wall_x.vision.1": 1, "wall_x.llm.3": 1}
    assert all(g is None or torch.isfinite(g).all() for g in grads)
    visual = policy.model.visual
    assert visual.blocks[0].attn.qkv.weight.grad.abs().sum() > 0  # through the biased block
    assert policy.model.model.layers[2].self_attn.q_proj.weight.grad.abs().sum() > 0
    assert "preprocess_inputs" not in vars(policy)


def test_batches_without_priors_run_unbiased():
    policy = build_act()
    batch = act_batch(policy)
    ref = policy.predict_action_chunk(batch)
    inj = ACTInjector(policy)
    with inj.reading_batches():
        assert torch.equal(policy.select_action(batch), ref[:, 0])
        assert inj.applied == {}


@pytest.mark.slow
def test_hint_train_policy_runs_lerobot_train_with_the_prior(tmp_path):
    """Two lerobot-train steps of a tiny ACT on a rendered dataset, through the CLI."""
    pytest.importorskip("accelerate")
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parents[1] / "data"))
    from test_render import H, W, write_gt_dataset

    from hint.cli import main
    from hint.data.render import RenderOptions, render_dataset
    from hint.injection import train as train_mod
    from hint.injection.adapters.act import feature_grid

    gt = write_gt_dataset(tmp_path / "gt")
    render_dataset(gt, tmp_path / "ds", RenderOptions(grid=feature_grid(H, W)[0]), progress=False)
    seen = []
    real = train_mod.train_policy
    monkey = pytest.MonkeyPatch()
    monkey.setattr(train_mod, "train_policy", lambda *a: seen.extend(real(*a)) or seen)
    try:
        rc = main(
            [
                "train-policy",
                "--",
                "--policy.type=act",
                "--policy.dim_model=32",
                "--policy.n_heads=4",
                "--policy.dim_feedforward=64",
                "--policy.n_encoder_layers=1",
                "--policy.n_decoder_layers=1",
                "--policy.n_vae_encoder_layers=1",
                "--policy.chunk_size=2",
                "--policy.n_action_steps=2",
                "--policy.pretrained_backbone_weights=null",
                "--policy.device=cpu",
                "--policy.push_to_hub=false",
                "--dataset.repo_id=local/ds",
                f"--dataset.root={tmp_path / 'ds'}",
                "--dataset.video_backend=pyav",
                f"--output_dir={tmp_path / 'run'}",
                "--steps=2",
                "--batch_size=2",
                "--num_workers=0",
                "--save_checkpoint=false",
                "--wandb.enable=false",
                "--log_freq=1",
            ]
        )
    finally:
        monkey.undo()
    assert rc == 0 and len(seen) == 1
    assert seen[0].applied == {"act.decoder.1.cross_attn": 1}  # the last step was biased
    assert no_hooks(seen[0].policy)
