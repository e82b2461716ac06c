"""Tests of the contact-building policy."""

import numpy as np
import pytest
import torch

from stages.policies import BatchError, ContactPolicy
from stages.policies.training import TrainConfig, Trainer
from tests.stages.policies.synthetic import contact_arrays, tiny_contact_config


def fitted(n: int = 8, **kw):
    config = tiny_contact_config(**kw)
    arrays = contact_arrays(n, config, seed=1)
    model = ContactPolicy(config)
    model.fit_normalization(arrays)
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():  # residual branches start at zero; make the condition visible
        for block in model.blocks:
            block.net[-1].weight.normal_(0.0, 0.3, generator=gen)
    batch = {k: torch.from_numpy(v.astype(np.float32)) for k, v in arrays.items()}
    return model.eval(), batch


@pytest.mark.parametrize("n_joints", [16, 22])
def test_sample_shape_is_wrist_pose_plus_joints(n_joints):
    model, batch = fitted(n_joints=n_joints)
    hand = model.sample(batch, generator=torch.Generator().manual_seed(0))
    assert hand.shape == (8, 6 + n_joints)
    assert torch.isfinite(hand).all()


def test_sample_is_invariant_to_point_order():
    model, batch = fitted()
    perm = torch.randperm(batch["points"].shape[1], generator=torch.Generator().manual_seed(2))
    shuffled = dict(batch, points=batch["points"][:, perm])
    a = model.sample(batch, generator=torch.Generator().manual_seed(0))
    b = model.sample(shuffled, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(a, b, atol=1e-5, rtol=0)
    c = model.sample(
        dict(batch, points=2.0 * batch["points"]), generator=torch.Generator().manual_seed(0)
    )
    assert (c - a).abs().max() > 1e-4  # the cloud's shape matters


def test_loss_decreases_and_samples_track_the_object_size():
    config = tiny_contact_config()
    arrays = contact_arrays(512, config, seed=0)
    model = ContactPolicy(config)
    model.fit_normalization(arrays)
    cfg = TrainConfig(steps=300, batch_size=64, lr=3e-3, schedule="cosine")
    losses = Trainer(model, arrays, cfg).run().losses
    assert np.mean(losses[-30:]) < 0.6 * np.mean(losses[:30])
    test = contact_arrays(64, config, seed=9)
    batch = {k: torch.from_numpy(v.astype(np.float32)) for k, v in test.items()}
    hand = model.sample(batch, steps=10, generator=torch.Generator().manual_seed(0)).numpy()
    truth = test["hand"]
    # joints open with the box width in the synthetic data; the policy must pick that up
    corr = np.corrcoef(hand[:, 6], truth[:, 6])[0, 1]
    assert corr > 0.8


def test_wrong_point_count_is_a_clear_error():
    model, batch = fitted()
    with pytest.raises(BatchError, match="points"):
        model.sample(dict(batch, points=batch["points"][:, :10]))


def test_top_anchor_reads_the_cloud_and_carries_placements_to_a_taller_object():
    config = tiny_contact_config(anchor="top")
    model = ContactPolicy(config)
    pts = torch.tensor([[[0.0, 0.0, 0.0], [0.02, 0.04, 0.1]]])
    torch.testing.assert_close(model.anchor(pts), torch.tensor([[0.01, 0.02, 0.1]]))
    assert not ContactPolicy(tiny_contact_config()).anchor(pts).any()
    # the synthetic hands sit 3 cm above the box top; train on low boxes, test on a tall one
    arrays = contact_arrays(512, config, seed=0)
    arrays["points"][..., 2] = np.abs(arrays["points"][..., 2])  # boxes resting on z = 0
    noise = np.random.default_rng(3).normal(0.0, 0.005, len(arrays["hand"]))
    arrays["hand"][:, 2] = arrays["points"][..., 2].max(axis=1) + 0.03 + noise
    tall = {k: v[:16].copy() for k, v in arrays.items()}
    tall["points"][..., 2] *= 3.0
    top = tall["points"][..., 2].max(axis=1)
    batch = {k: torch.from_numpy(v.astype(np.float32)) for k, v in tall.items()}
    errors = {}
    for anchor in ("none", "top"):
        m = ContactPolicy(tiny_contact_config(anchor=anchor))
        m.fit_normalization(arrays)
        Trainer(m, arrays, TrainConfig(steps=150, batch_size=64, lr=3e-3)).run()
        z = m.sample(batch, generator=torch.Generator().manual_seed(0)).numpy()[:, 2]
        errors[anchor] = float(np.abs(z - (top + 0.03)).mean())
    assert errors["top"] < 0.01 < errors["none"]
    with pytest.raises(ValueError, match="anchor"):
        tiny_contact_config(anchor="bottom")


def test_goal_frame_turns_a_sample_as_rotate_sample_does():
    from stages.relocation.geometry import rotate_sample

    config = tiny_contact_config(n_joints=4, frame="goal", wrist_origin=(0.1, -0.2, 0.3))
    model = ContactPolicy(config)
    rng = np.random.default_rng(0)
    pts = (0.03 * rng.normal(size=(32, 3))).astype(np.float32)
    goal = np.array([0.05, 0.03, 0.4], np.float32)
    hand = np.r_[0.05 * rng.normal(size=3), rng.uniform(-1, 1, 3), rng.normal(size=4)]
    hand = hand.astype(np.float32)
    centre = pts[:, :2].mean(0)
    want = rotate_sample(pts, goal, hand, 0.7, centre, np.array(config.wrist_origin))
    t = [torch.as_tensor(x[None]) for x in (pts, goal, hand)]
    got = model.turn(*t, torch.tensor([0.7]), torch.as_tensor(centre[None]))
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g[0].numpy(), w, atol=1e-6)
    # the goal's direction is turned onto +x; a goal without one is not turned
    turn = model.goal_turn(t[0], torch.tensor([[0.0, 0.05, 0.0], [0.0, 0.0, 0.3]]))
    torch.testing.assert_close(turn, torch.tensor([-np.pi / 2, 0.0]))


def test_goal_frame_policy_is_equivariant_to_turns_of_the_scene():
    """The same noise on a scene turned by 1 rad gives the placement turned by 1 rad: the
    policy need not learn the turn (a table-frame policy does not have this property)."""
    from stages.relocation.geometry import rotate_sample

    for frame, equivariant in (("goal", True), ("table", False)):
        model, batch = fitted(frame=frame, wrist_origin=(0.2, 0.0, 0.1))
        a = model.sample(batch, generator=torch.Generator().manual_seed(0)).numpy()
        turned = [
            rotate_sample(p, g, h, 1.0, p[:, :2].mean(0), np.array([0.2, 0.0, 0.1]))
            for p, g, h in zip(batch["points"].numpy(), batch["goal"].numpy(), a, strict=True)
        ]
        tb = {
            "points": torch.as_tensor(np.stack([t[0] for t in turned])),
            "goal": torch.as_tensor(np.stack([t[1] for t in turned])),
        }
        b = model.sample(tb, generator=torch.Generator().manual_seed(0)).numpy()
        want = np.stack([t[2] for t in turned])
        err = np.abs(b[:, :3] - want[:, :3]).max()
        assert (err < 1e-4) == equivariant, (frame, err)


def test_learned_score_separates_placements_from_their_failures_and_picks_the_best():
    """Trained with score_weight, the score ranks the training placements above copies moved
    into / off / around the object; sample_best keeps the highest scored of n draws, and
    n = 1 is sample itself."""
    config = tiny_contact_config(score_weight=1.0, wrist_origin=(0.0, 0.0, 0.0))
    arrays = contact_arrays(512, config, seed=0)
    model = ContactPolicy(config)
    model.fit_normalization(arrays)
    Trainer(model, arrays, TrainConfig(steps=300, batch_size=64, lr=3e-3)).run()
    test = contact_arrays(64, config, seed=9)
    batch = {k: torch.from_numpy(v.astype(np.float32)) for k, v in test.items()}
    gen = torch.Generator().manual_seed(1)
    neg = model.negatives(batch["points"], batch["hand"], gen)
    assert (neg - batch["hand"]).abs().amax(dim=1).min() > 5e-3  # every copy is moved
    pos_s, neg_s = model.score(batch), model.score({**batch, "hand": neg})
    assert (pos_s > neg_s).float().mean() > 0.8
    one = {k: v[:2] for k, v in batch.items() if k != "hand"}
    a = model.sample_best(one, 1, generator=torch.Generator().manual_seed(0))
    b = model.sample(one, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(a, b)
    many = {k: v.repeat_interleave(8, dim=0) for k, v in one.items()}
    drawn = model.sample(many, generator=torch.Generator().manual_seed(0))
    best = model.sample_best(one, 8, generator=torch.Generator().manual_seed(0))
    scores = model.score({**many, "hand": drawn}).reshape(2, 8)
    for i in range(2):
        torch.testing.assert_close(best[i], drawn[i * 8 + int(scores[i].argmax())])
    with pytest.raises(ValueError, match="score_weight"):
        ContactPolicy(tiny_contact_config()).score({**one, "hand": a})


def test_back_anchor_is_the_goal_frames_back_of_the_cloud_and_needs_that_frame():
    model = ContactPolicy(tiny_contact_config(frame="goal", anchor="back"))
    pts = torch.tensor([[[0.0, 0.0, 0.0], [0.04, 0.02, 0.1], [-0.03, -0.02, 0.05]]])
    torch.testing.assert_close(model.anchor(pts), torch.tensor([[-0.03, 0.0, 0.1]]))
    with pytest.raises(ValueError, match="anchor=back needs .*frame=goal"):
        tiny_contact_config(anchor="back")
