"""The frozen base policy: training, checkpoint round trip, bad checkpoints."""

import numpy as np
import pytest

from stages.policies.training import TrainConfig
from stages.primitives.demos import Episode
from stages.primitives.policy import FlowSkillPolicy, SkillFlowConfig, load_policy, save_policy
from stages.primitives.policy_train import demo_arrays, train_policy
from stages.primitives.skill import SkillError


def _episodes(n=3, t=20, obs_dim=37, a_dim=28):
    rng = np.random.default_rng(0)
    out = []
    for _ in range(n):
        obs = np.cumsum(rng.normal(0, 0.01, (t + 1, obs_dim)), axis=0)
        # a deterministic function of the observation (learnable from it)
        labels = obs[:-1, :a_dim] + 0.05 + 2.0 * obs[:-1, 28 + np.arange(a_dim) % 9]
        out.append(Episode(obs, labels, labels, True, t, 0.1, "", 1.0))
    return out


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    cfg = SkillFlowConfig(width=64, depth=2, horizon=1)
    net, losses = train_policy(_episodes(), cfg, TrainConfig(steps=300, batch_size=32, lr=3e-3))
    path = save_policy(tmp_path_factory.mktemp("policy") / "GraspBall", "GraspBall", net)
    return net, losses, path


def test_demo_arrays_pair_histories_with_future_labels():
    eps = _episodes(n=1, t=5)
    arr = demo_arrays(eps, history=2, horizon=3)
    assert arr["obs"].shape == (5, 2, 37) and arr["actions"].shape == (5, 3, 28)
    np.testing.assert_array_equal(arr["actions"][1], eps[0].labels[1:4])
    np.testing.assert_array_equal(arr["obs"][0, 0], eps[0].obs[0])  # repeated before the start
    np.testing.assert_array_equal(arr["obs"][3], eps[0].obs[2:4])
    np.testing.assert_array_equal(arr["actions"][4, 2], eps[0].labels[4])  # repeated past the end


def test_training_lowers_the_loss(trained):
    _, losses, _ = trained
    assert np.mean(losses[-10:]) < 0.7 * np.mean(losses[:10])


def test_checkpoint_round_trip_gives_the_same_action(trained):
    net, _, path = trained
    history = _episodes(n=1)[0].obs[4:6]
    policy = load_policy(path)
    assert policy.skill == "GraspBall" and policy.history == 2
    a = policy.act(history)
    again = load_policy(path)
    np.testing.assert_array_equal(a, again.act(history))
    assert a.shape == (28,)
    policy.reset()
    np.testing.assert_array_equal(a, policy.act(history))
    # the policy learned the labels' function of the observation (roughly)
    truth = history[-1, :28] + 0.05 + 2.0 * history[-1, 28 + np.arange(28) % 9]
    spread = np.std(truth - history[-1, :28])
    assert np.sqrt(np.mean((a - truth) ** 2)) < 0.5 * max(spread, 0.05)
    with pytest.raises(SkillError, match="obs_history shape"):
        policy.act(history[:1])


def test_corrupt_or_missing_checkpoint_is_a_one_line_error(trained, tmp_path):
    _, _, path = trained
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "config.json").write_text((path / "config.json").read_text())
    (bad / "model.pt").write_bytes((path / "model.pt").read_bytes()[:100])
    for p, match in ((bad, "cannot be read"), (tmp_path / "nothing", "does not exist")):
        with pytest.raises(SkillError, match=match) as e:
            load_policy(p)
        assert "\n" not in str(e.value) and str(p) in str(e.value)
    (bad / "config.json").write_text("{not json")
    with pytest.raises(SkillError, match="not valid JSON"):
        load_policy(bad)


def test_execute_k_plays_the_chunk_then_replans(tmp_path):
    cfg = SkillFlowConfig(width=32, depth=1, horizon=4)
    net, _ = train_policy(_episodes(), cfg, TrainConfig(steps=20, batch_size=16))
    path = save_policy(tmp_path / "GraspBall", "GraspBall", net, execute=3)
    policy = load_policy(path)
    assert policy.execute == 3
    h1, h2 = _episodes(n=1)[0].obs[4:6], _episodes(n=1)[0].obs[14:16]
    chunk1, chunk2 = policy.act_chunk(h1), policy.act_chunk(h2)
    policy.reset()
    got = [policy.act(h1)] + [policy.act(h2) for _ in range(3)]
    # three actions of h1's chunk (the later histories unread), then h2's first
    np.testing.assert_array_equal(np.array(got[:3]), chunk1[:3])
    np.testing.assert_array_equal(got[3], chunk2[0])
    policy.reset()  # a new episode drops the rest of the chunk
    np.testing.assert_array_equal(policy.act(h2), chunk2[0])
    assert load_policy(save_policy(tmp_path / "old", "GraspBall", net)).execute == 1
    with pytest.raises(SkillError, match="execute 5 must be in 1 .. horizon"):
        FlowSkillPolicy("GraspBall", net, execute=5)


def test_ensemble_executes_the_mean_of_the_overlapping_chunks(tmp_path):
    """execute 2, horizon 4: every step's action is the (weighted) mean of the stored chunks'
    actions for that step; a chunk drops out once the horizon has passed."""
    cfg = SkillFlowConfig(width=32, depth=1, horizon=4)
    net, _ = train_policy(_episodes(), cfg, TrainConfig(steps=20, batch_size=16))
    obs = _episodes(n=1)[0].obs
    hs = [obs[2 * k : 2 * k + 2] for k in range(4)]
    plain = FlowSkillPolicy("GraspBall", net, execute=2)
    c0, c2, c4 = (plain.act_chunk(hs[k]) for k in range(3))
    for decay in (0.0, 0.5):
        path = save_policy(
            tmp_path / f"p{decay}", "GraspBall", net, execute=2, ensemble=True, ensemble_decay=decay
        )
        policy = load_policy(path)
        assert policy.ensemble and policy.ensemble_decay == decay and policy.execute == 2
        got = [policy.act(hs[t // 2]) for t in range(6)]

        def mix(old, new, age_new, decay=decay):  # the older chunk: 2 steps older
            w_new, w_old = np.exp(-decay * age_new), np.exp(-decay * (age_new + 2))
            return (w_old * old + w_new * new) / (w_old + w_new)

        np.testing.assert_allclose(got[0], c0[0], atol=1e-12)
        np.testing.assert_allclose(got[1], c0[1], atol=1e-12)
        np.testing.assert_allclose(got[2], mix(c0[2], c2[0], 0), atol=1e-12)
        np.testing.assert_allclose(got[3], mix(c0[3], c2[1], 1), atol=1e-12)
        np.testing.assert_allclose(got[4], mix(c2[2], c4[0], 0), atol=1e-12)  # c0 expired
        policy.reset()  # a new episode forgets the chunks
        np.testing.assert_allclose(policy.act(hs[2]), c4[0], atol=1e-12)
    assert not load_policy(save_policy(tmp_path / "old", "GraspBall", net)).ensemble
    with pytest.raises(SkillError, match="ensemble_decay -1.0 must be >= 0"):
        FlowSkillPolicy("GraspBall", net, ensemble=True, ensemble_decay=-1.0)
