"""Seed the server run.sh started with things path parameters can name: a model `st-model`,
a dataset `st-data` and an env session, whose id goes to $MPG_ST_SESSION_FILE."""

import json
import os
import urllib.request

BASE = os.environ["MPG_ST_BASE"]
TOKEN = os.environ["MPG_ST_TOKEN"]
ENV = "MPG-GridCorners-BottomLeft-v0"


def call(method, path, body=None):
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(BASE + path, data=data, method=method)
    req.add_header("Authorization", f"Bearer {TOKEN}")
    req.add_header("Content-Type", "application/json")
    with urllib.request.urlopen(req, timeout=120) as r:
        return r.status, json.loads(r.read() or b"null")


status, _ = call(
    "POST",
    "/v1/models",
    {
        "name": "st-model",
        "env_id": ENV,
        "config": {"hidden": 32, "lstm_hidden": 16, "demo_len": 8, "batch_size": 32},
        "seed": 1,
        "demos": {"target_episodes": 2, "pool": [["MPG-GridCorners-TopRight-v0", 4]]},
    },
)
assert status == 201, status
obs = [[float(i % 3), float(i % 4), 0.0] for i in range(6)]
status, _ = call(
    "POST",
    "/v1/datasets",
    {
        "name": "st-data",
        "tasks": [ENV],
        "episodes": [{"observations": obs, "actions": [[1.0]] * 5}],
    },
)
assert status == 201, status
status, session = call("POST", "/v1/envs", {"id": ENV})
assert status == 201, status
with open(os.environ["MPG_ST_SESSION_FILE"], "w") as f:
    f.write(session["session"])
print("seeded st-model, st-data and a session")
