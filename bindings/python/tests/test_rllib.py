"""mpg.rllib: RLlib's PPO with 2 EnvRunners on the MPG reward served by `mpg serve`.

The end-to-end tests run examples/python/rllib_ppo_mpg.py --quick in a fresh process (it starts
the server and a local Ray cluster): they need ray[rllib] and the release `mpg` binary
($MPG_BIN), so they run in the Ray stage (bindings/python/run_ray_tests.sh, MPG_TEST_RAY=1),
where a missing one fails rather than skips. The client's error tests need neither.
"""

import glob
import importlib.util
import os
import pathlib
import re
import socket
import subprocess
import sys

import numpy as np
import pytest

import mpg
import mpg.rllib

ROOT = pathlib.Path(__file__).resolve().parents[3]
EXAMPLE = ROOT / "examples" / "python" / "rllib_ppo_mpg.py"
RAY_STAGE = os.environ.get("MPG_TEST_RAY") == "1"
MPG_BIN = os.environ.get("MPG_BIN", str(ROOT / "target" / "release" / "mpg"))


def need_ray():
    missing = [m for m in ("ray", "torch") if importlib.util.find_spec(m) is None]
    if not missing and not os.path.exists(MPG_BIN):
        missing = [f"the mpg binary ({MPG_BIN})"]
    if missing:
        if RAY_STAGE:
            pytest.fail(f"{', '.join(missing)} missing in the Ray stage (bindings/python/run_ray_tests.sh)")
        pytest.skip(f"{', '.join(missing)} not available (bindings/python/run_ray_tests.sh installs them)")


def run_example(*args, cwd):
    env = dict(os.environ, MPG_BIN=MPG_BIN)
    return subprocess.run(
        [sys.executable, str(EXAMPLE), *args], cwd=cwd, capture_output=True, text=True, timeout=900, env=env
    )


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_server_that_is_not_there_is_an_error_naming_its_url():
    port = free_port()  # closed again: nothing listens there
    client = mpg.rllib.RewardClient(f"http://127.0.0.1:{port}", "maze", timeout=5)
    with pytest.raises(mpg.rllib.RewardServerError, match=rf"reward server http://127\.0\.0\.1:{port} unreachable"):
        client.describe()
    obs = np.zeros((2, 12), np.float32)
    with pytest.raises(mpg.rllib.RewardServerError, match=rf"http://127\.0\.0\.1:{port}"):
        client.infer(obs, np.zeros((2, 2), np.float32), obs, np.zeros(2, np.float32))
    assert isinstance(mpg.rllib.RewardServerError("x"), mpg.MpgError)


def test_a_malformed_url_is_refused():
    with pytest.raises(mpg.rllib.RewardServerError, match="expected http://HOST:PORT"):
        mpg.rllib.RewardClient("ftp://example", "maze")


def test_ppo_with_two_env_runners_trains_on_the_served_reward(tmp_path):
    need_ray()
    rec = tmp_path / "rec"
    proc = run_example("--quick", "--record", str(rec), cwd=tmp_path)
    out = proc.stdout
    assert proc.returncode == 0, f"{out[-3000:]}\n{proc.stderr[-5000:]}"
    assert re.search(r"success before: \d+/2", out) and re.search(r"success after: \d+/2", out), out
    iters = [ln for ln in out.splitlines() if ln.startswith("iter ")]
    assert len(iters) == 3, out  # the bounded run stopped by itself after its 3 iterations
    assert "done: 3 iterations" in out
    assert "ray node: 127.0.0.1" in out  # the local cluster is on loopback only

    # The server's observe count is the transitions RLlib sampled.
    m = re.search(r"sampled (\d+) transitions; the server observed (\d+)", out)
    assert m, out
    sampled, observed = int(m.group(1)), int(m.group(2))
    assert sampled == observed and sampled >= 3 * 256

    # Every sampled transition was rewarded through a batch the runners recorded: the rows
    # they wrote cover the server's log exactly, once each, in two EnvRunners' batches.
    batches = sorted(glob.glob(str(rec / "batch-*.npz")))
    starts = [int(pathlib.Path(b).stem.split("-")[1]) for b in batches]
    data = [dict(np.load(b)) for b in batches]
    rows = [len(d["done"]) for d in data]
    assert sum(rows) == observed
    assert [s for s in starts] == list(np.cumsum([0] + rows[:-1])), "batches overlap or leave gaps in the log"
    assert len(batches) >= 2 * 3, "fewer batches than 2 EnvRunners x 3 iterations"

    # Each batch's rewards (read back from the episodes RLlib returned) are the scores of the
    # server's model as it was when the batch was logged: the checkpoint it had then, loaded
    # in-process. Updates run only between iterations, so that is the latest snapshot taken at
    # or before the batch's first row.
    ckpts = {int(pathlib.Path(c).name.split("-")[1]): c for c in glob.glob(str(rec / "ckpt-*"))}
    assert 0 in ckpts and len(ckpts) == 4, sorted(ckpts)  # after pretrain, after each of 3 updates
    models = {k: mpg.RewardModel.load(c) for k, c in ckpts.items()}
    used = set()
    for start, d in zip(starts, data):
        key = max(k for k in ckpts if k <= start)
        used.add(key)
        want = models[key].score(d["obs"], d["action"], d["next_obs"], d["done"])["reward"]
        np.testing.assert_allclose(d["reward"], want, rtol=0, atol=1e-5)
        assert np.all(np.abs(d["action"]) <= 1.0)
    assert len(used) == 3, "the batches of all three iterations map to their own checkpoint"
    # The mapping matters: the updated reward scores a batch differently from the pretrained one.
    first, last = data[0], data[-1]
    k_last = max(used)
    a = models[0].score(last["obs"], last["action"], last["next_obs"], last["done"])["reward"]
    b = models[k_last].score(last["obs"], last["action"], last["next_obs"], last["done"])["reward"]
    assert not np.allclose(a, b, atol=1e-5), "the updates left the reward unchanged"
    # The learned reward is dense, the env's own is 0 almost everywhere off the goal.
    assert np.count_nonzero(first["reward"]) > len(first["reward"]) // 2


def test_a_runner_whose_server_is_gone_fails_the_run(tmp_path):
    need_ray()
    proc = run_example("--quick", "--stop-server-before-iteration", "1", cwd=tmp_path)
    assert proc.returncode != 0, proc.stdout[-3000:]
    assert "iter 0:" in proc.stdout and "iter 1:" not in proc.stdout and "done:" not in proc.stdout
    # The runner's own error names the URL and the call (streamed from the runner by Ray, which
    # then ends that EnvRunner), and the driver says why the runner died.
    url = r"http://127\.0\.0\.1:\d+"
    runner = rf"\(SingleAgentEnvRunner pid=\d+\).*RewardServerError: reward server {url} unreachable \(POST {url}/v1/models/maze/observe\)"
    assert re.search(runner, proc.stderr), proc.stderr[-5000:]
    assert re.search(rf"error: an EnvRunner died; reward server {url} unreachable", proc.stderr), proc.stderr[-5000:]
