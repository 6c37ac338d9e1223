import json

import numpy as np
import pytest

from hint.bench.action_noise import ActionNoise, NoisyExecution, ou_step
from hint.bench.collect import EPISODES_FILE, CollectConfig, collect


def test_ou_noise_has_the_stated_std_and_correlation_time():
    rng = np.random.default_rng(0)
    std, dt, tau = np.array([0.01, 0.05]), 0.1, 0.5
    n, xs = std * rng.standard_normal(2), []
    for _ in range(40_000):
        n = ou_step(n, std, dt, tau, rng)
        xs.append(n)
    xs = np.asarray(xs)
    np.testing.assert_allclose(xs.std(axis=0), std, rtol=0.05)
    lag = round(tau / dt)  # autocorrelation after tau is 1/e
    corr = np.mean(xs[lag:] * xs[:-lag], axis=0) / xs.var(axis=0)
    np.testing.assert_allclose(corr, np.exp(-1), atol=0.05)


def test_noisy_execution_spares_the_gripper_scales_contact_and_wraps_yaw():
    noise = ActionNoise(xy=0.02, z=0.004, yaw=0.5, tau=0.5, contact_scale=0.25)
    cmd = np.array([0.1, 0.4, 0.2, 3.1, 0.7, -0.1, 0.4, 0.2, -3.1, 1.0], dtype=np.float32)
    a, b = NoisyExecution(noise, 2, 0.1, seed=3), NoisyExecution(noise, 2, 0.1, seed=3)
    offsets = []
    for t in range(200):
        n = a.n.copy()
        out = a.perturb(cmd, pattern=2 if t % 2 else 1)
        np.testing.assert_array_equal(out, b.perturb(cmd, pattern=2 if t % 2 else 1))
        assert out[4] == cmd[4] and out[9] == cmd[9]  # gripper never perturbed
        assert np.all(np.abs(out[[3, 8]]) <= np.pi)  # yaw wrapped, not pushed past pi
        scale = 0.25 if t % 2 else 1.0
        np.testing.assert_allclose(
            out[[0, 1, 2, 5, 6, 7]],
            cmd[[0, 1, 2, 5, 6, 7]] + scale * n[[0, 1, 2, 5, 6, 7]],
            atol=1e-6,
        )
        offsets.append(n)
    assert np.std(np.asarray(offsets)[:, 0]) > 0.01  # it does move the arm
    other = NoisyExecution(noise, 2, 0.1, seed=4).perturb(cmd, 1)
    assert not np.allclose(other, NoisyExecution(noise, 2, 0.1, seed=3).perturb(cmd, 1))


def test_contact_tau_lets_the_approach_offset_fade_out_while_grasping():
    noise = ActionNoise(xy=0.02, z=0.004, yaw=0.3, contact_tau=0.3)
    cmd = np.array([0.1, 0.4, 0.2, 0.5, 1.0], dtype=np.float32)
    ex = NoisyExecution(noise, 1, 0.1, seed=5)
    for _ in range(10):  # approach: full noise
        ex.perturb(cmd, pattern=1)
    n0 = ex.n.copy()
    assert np.abs(n0[:2]).max() > 1e-3
    offsets = [ex.perturb(cmd, pattern=2) - cmd for _ in range(9)]  # the 0.9 s descent
    decay = np.exp(-0.1 / 0.3)
    for k, off in enumerate(offsets):  # the approach's offset, fading, and nothing new
        np.testing.assert_allclose(off[:3], decay**k * n0[:3], atol=1e-6)
    assert np.abs(ex.n[:2]).max() < 0.06 * np.abs(n0[:2]).max()  # ~5% left at the close
    ex.perturb(cmd, pattern=6)  # the carry draws new noise again
    assert not np.allclose(ex.n, decay**10 * n0, atol=1e-4)


def test_free_move_xy_widens_only_the_free_moves_and_relaxes_smoothly():
    noise = ActionNoise(xy=0.01, z=0.004, yaw=0.05, contact_tau=0.3, free_move_xy=0.03)
    np.testing.assert_allclose(noise.std(2, pattern=1), np.tile([0.03, 0.03, 0.004, 0.05, 0], 2))
    np.testing.assert_allclose(noise.std(2, pattern=6), np.tile([0.01, 0.01, 0.004, 0.05, 0], 2))
    np.testing.assert_allclose(noise.std(2), noise.std(2, pattern=6))
    assert ActionNoise(free_move_xy=0.02).enabled
    # without it, the same draws as before the option existed (old collections reproduce)
    old, new = ActionNoise(xy=0.01, z=0.004), ActionNoise(xy=0.01, z=0.004, free_move_xy=0.0)
    a, b = NoisyExecution(old, 2, 0.1, seed=7), NoisyExecution(new, 2, 0.1, seed=7)
    np.testing.assert_array_equal(a.n, b.n)
    cmd = np.zeros(10, dtype=np.float32)
    for pattern in [1] * 5 + [2] * 5 + [6] * 5:
        np.testing.assert_array_equal(a.perturb(cmd, pattern), b.perturb(cmd, pattern))

    def xy_offsets(pattern: int, steps: int = 20_000) -> np.ndarray:
        ex = NoisyExecution(noise, 1, 0.1, seed=1)
        return np.asarray([ex.perturb(np.zeros(5, np.float32), pattern)[:2] for _ in range(steps)])

    np.testing.assert_allclose(xy_offsets(1).std(0), 0.03, rtol=0.1)  # free moves: wide
    np.testing.assert_allclose(xy_offsets(6)[100:].std(0), 0.01, rtol=0.1)  # carry: narrow
    # a pattern change does not make the hand jump: it relaxes with the OU time constant
    ex = NoisyExecution(noise, 1, 0.1, seed=2)
    before = ex.perturb(np.zeros(5, np.float32), 1)
    after = ex.perturb(np.zeros(5, np.float32), 6)
    assert np.abs(after[:2] - before[:2]).max() < 0.03


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"xy": -0.01}, "xy must be"),
        ({"yaw": float("nan")}, "yaw must be"),
        ({"tau": 0.0}, "tau must be"),
        ({"contact_scale": 1.5}, "contact_scale"),
        ({"contact_tau": -0.1}, "contact_tau"),
        ({"free_move_xy": -0.02}, "free_move_xy must be"),
    ],
)
def test_bad_noise_settings_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ActionNoise(**kwargs)


def test_noise_needs_ee_actions():
    with pytest.raises(ValueError, match="needs action_space='ee'"):
        CollectConfig(action_space="joint", noise=ActionNoise(xy=0.01))


def test_noisy_collect_records_clean_labels_off_the_path(tmp_path):
    from hint.data.schema import open_dataset

    base = {"task": "spelling", "split": "id", "episodes": 1, "seed": 0, "image_size": 48}
    noise = ActionNoise(xy=0.015, z=0.003, yaw=0.08)
    clean_root, noisy_root = tmp_path / "clean", tmp_path / "noisy"
    collect(clean_root, CollectConfig(**base, action_space="ee"), progress=False)
    collect(noisy_root, CollectConfig(**base, action_space="ee", noise=noise), progress=False)

    def columns(root):
        hf = open_dataset(root).hf_dataset.with_format("numpy")
        return (
            np.asarray(hf["action"]),
            np.asarray(hf["observation.ee_pose"]),
            np.asarray(hf["hint.pattern"]).reshape(-1),
        )

    (a0, p0, lab0), (a1, p1, lab1) = columns(clean_root), columns(noisy_root)
    # the first move (free approach) is planned before anything was touched: the noisy run's
    # labels are exactly the clean expert's commands, while its arm is somewhere else
    first = int(np.argmax(lab0 != lab0[0]))
    assert first > 5 and np.all(lab1[:first] == lab0[0])
    np.testing.assert_array_equal(a1[:first], a0[:first])
    xy = [0, 1, 5, 6]
    clean_dev = np.median(np.abs(p0[1:first, xy] - a0[: first - 1, xy]))
    noisy_dev = np.median(np.abs(p1[1:first, xy] - a1[: first - 1, xy]))
    assert clean_dev < 0.005 and noisy_dev > 2 * clean_dev
    # the log names the noise, and resuming with other noise is refused
    rec = json.loads((noisy_root / "meta" / EPISODES_FILE).read_text().splitlines()[0])
    assert rec["action_noise"] == noise.as_dict()
    with pytest.raises(ValueError, match="action noise"):
        collect(noisy_root, CollectConfig(**base, action_space="ee"), progress=False)
    # a log written before contact_tau existed lacks it and still counts as the default
    log = noisy_root / "meta" / EPISODES_FILE
    legacy = [json.loads(line) for line in log.read_text().splitlines()]
    for r in legacy:
        del r["action_noise"]["contact_tau"]
    log.write_text("".join(json.dumps(r) + "\n" for r in legacy))
    collect(noisy_root, CollectConfig(**base, action_space="ee", noise=noise), progress=False)
    with pytest.raises(ValueError, match="action noise"):
        fading = ActionNoise(xy=0.015, z=0.003, yaw=0.08, contact_tau=0.3)
        collect(noisy_root, CollectConfig(**base, action_space="ee", noise=fading), progress=False)
