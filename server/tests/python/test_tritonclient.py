"""Conformance of `mpg serve` with NVIDIA's Triton HTTP client (`tritonclient[http]`), a client
the project did not write: health, metadata, inference with JSON tensors and with the binary
tensor data extension (the client's default), and its error handling.

Run: MPG_BIN=target/release/mpg python -m pytest server/tests/python/test_tritonclient.py
(needs `pip install "tritonclient[http]" numpy pytest`).
"""

import json
import os
import pathlib
import subprocess
import tempfile
import urllib.request

import numpy as np
import pytest
import tritonclient.http as httpclient
from tritonclient.utils import InferenceServerException

ROOT = pathlib.Path(__file__).resolve().parents[3]
MPG = os.environ.get("MPG_BIN", str(ROOT / "target" / "release" / "mpg"))


@pytest.fixture(scope="module")
def server():
    data = tempfile.mkdtemp(prefix="mpg-triton-")
    proc = subprocess.Popen(
        [MPG, "serve", "--addr", "127.0.0.1:0", "--data-dir", data],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        line = proc.stdout.readline()
        assert line.startswith("listening on http://"), line
        url = line.split("http://", 1)[1].strip()
        body = json.dumps(
            {
                "name": "grid",
                "env_id": "MPG-GridCorners-BottomLeft-v0",
                "config": {"hidden": 32, "lstm_hidden": 16, "demo_len": 8, "batch_size": 32},
                "demos": {"target_episodes": 2, "pool": [["MPG-GridCorners-TopRight-v0", 4]]},
            }
        ).encode()
        req = urllib.request.Request(f"http://{url}/v1/models", data=body, method="POST")
        with urllib.request.urlopen(req, timeout=60) as r:
            assert r.status == 201
        yield url
    finally:
        proc.terminate()
        proc.wait(timeout=30)


OBS = np.array([[3, 3, 0], [2, 1, 2], [0, 0, 1]], dtype=np.float32)
ACT = np.array([[1], [2], [0]], dtype=np.float32)
NEXT = np.array([[3, 2, 1], [1, 1, 2], [0, 0, 2]], dtype=np.float32)


def inputs(binary):
    out = []
    for name, x in (("obs", OBS), ("action", ACT), ("next_obs", NEXT)):
        t = httpclient.InferInput(name, list(x.shape), "FP32")
        t.set_data_from_numpy(x, binary_data=binary)
        out.append(t)
    return out


def test_health_and_metadata(server):
    c = httpclient.InferenceServerClient(url=server)
    assert c.is_server_live()
    assert c.is_server_ready()
    assert c.is_model_ready("grid")
    meta = c.get_model_metadata("grid")
    assert [i["name"] for i in meta["inputs"]][:3] == ["obs", "action", "next_obs"]
    assert [o["name"] for o in meta["outputs"]][0] == "reward"


def test_json_and_binary_tensors_give_the_same_scores(server):
    c = httpclient.InferenceServerClient(url=server)
    # The client's defaults: binary inputs, binary outputs.
    default = c.infer("grid", inputs(True))
    as_json = c.infer(
        "grid",
        inputs(False),
        outputs=[httpclient.InferRequestedOutput("reward", binary_data=False)],
    )
    mixed = c.infer(
        "grid",
        inputs(True),
        outputs=[
            httpclient.InferRequestedOutput("reward", binary_data=True),
            httpclient.InferRequestedOutput("proximity", binary_data=False),
        ],
    )
    r = default.as_numpy("reward")
    assert r.shape == (3,) and r.dtype == np.float32
    assert np.isfinite(r).all()
    np.testing.assert_array_equal(r, as_json.as_numpy("reward"))
    np.testing.assert_array_equal(r, mixed.as_numpy("reward"))
    np.testing.assert_array_equal(default.as_numpy("proximity"), mixed.as_numpy("proximity"))
    for name in ("discriminator", "proximity", "proximity_next"):
        assert default.as_numpy(name).shape == (3,)


def test_errors_reach_the_client_as_messages(server):
    c = httpclient.InferenceServerClient(url=server)
    with pytest.raises(InferenceServerException) as e:
        c.infer("nope", inputs(True))
    assert "nope" in e.value.message()
    bad = inputs(True)[:2]
    with pytest.raises(InferenceServerException) as e:
        c.infer("grid", bad)
    assert "next_obs" in e.value.message()
    with pytest.raises(InferenceServerException):
        c.get_model_metadata("nope")
