"""Ray RLlib (new API stack) with MPG: the envs in every EnvRunner, the MPG reward from `mpg serve`.

The learned reward is trained online from the policy's own transitions, so a cluster needs one
reward model that every EnvRunner feeds and reads: `mpg serve` holds it, and this module wires
RLlib to it (pinned against ``ray[rllib]==2.61.0``)::

    import mpg.rllib
    from ray.rllib.algorithms.ppo import PPOConfig

    mpg.rllib.register_envs()          # tune's registry; each EnvRunner imports mpg in the creator
    config = (
        PPOConfig()
        .environment("MPG-Maze2D-v0", env_config={"horizon": 200})
        .env_runners(num_env_runners=2)
        .callbacks(mpg.rllib.reward_callback("http://127.0.0.1:8080", "maze", update_steps=10))
        .fault_tolerance(restart_failed_env_runners=False)
    )

The reward hook is an :class:`MPGRewardCallback` (an ``RLlibCallback``): at the end of every
``EnvRunner.sample()`` (``on_sample_end``, whose episodes RLlib documents as mutable training
data) it sends the whole batch's transitions to the server in two requests, ``observe`` (the
model's online buffer, logged durably) and the Open Inference Protocol ``infer`` (binary
tensors), and writes the returned rewards into the episodes in place of the env's. On the
driver, ``on_train_result`` runs one ``update`` job per training iteration and polls it to its
end, then checks that the server logged exactly the transitions RLlib sampled.

A server that cannot be reached or answers an error raises :class:`RewardServerError` naming
the URL, in the EnvRunner, so that ``sample()`` fails instead of returning the env's rewards
(RLlib 2.61 then ends that EnvRunner; its error is in the runner's log, which Ray streams to the
driver, and the driver's ``train()`` raises ``ActorDiedError``). Keep
``config.fault_tolerance(restart_failed_env_runners=False)``: a restarted runner would go on
sampling.

Limits: for synchronous algorithms (PPO): an asynchronous one samples while the update job runs,
and the server answers those batches 409, which this hook raises. The transitions sent are the
episodes' as RLlib stores them, so an env-to-module connector that rewrites the episodes'
observations (``MeanStdFilter``) would have the reward score the rewritten ones: leave them out.
A sample is sent as one request (the server takes at most 65,536 rows and 16 MiB of JSON).
"""

from __future__ import annotations

import http.client
import json
import time
import urllib.parse
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Type

import gymnasium
import numpy as np

from .errors import MpgError

__all__ = [
    "RewardServerError",
    "RewardClient",
    "EnvCreator",
    "register_envs",
    "episode_transitions",
    "MPGRewardCallback",
    "reward_callback",
]


class RewardServerError(MpgError, ConnectionError):
    """The reward server could not be reached, or answered an error; the message names its URL."""


class RewardClient:
    """A small client for one reward model of `mpg serve` (stdlib only; one kept-alive connection).

    ``url``: the server's base URL (``http://host:port``); ``model``: the model's name;
    ``token``: the server's bearer token, if it has one; ``timeout``: seconds per request.
    """

    def __init__(self, url: str, model: str, *, token: Optional[str] = None, timeout: float = 60.0) -> None:
        parts = urllib.parse.urlsplit(url if "//" in url else f"http://{url}")
        if parts.scheme not in ("http", "https") or not parts.hostname:
            raise RewardServerError(f"reward server URL {url!r}: expected http://HOST:PORT")
        self.url = f"{parts.scheme}://{parts.netloc}"
        self.model = model
        self._host, self._port, self._https = parts.hostname, parts.port, parts.scheme == "https"
        self._token = token
        self._timeout = timeout
        self._conn: Optional[http.client.HTTPConnection] = None
        self._model_path = urllib.parse.quote(model, safe="")

    # -- transport ---------------------------------------------------------------------------

    def _connect(self) -> http.client.HTTPConnection:
        cls = http.client.HTTPSConnection if self._https else http.client.HTTPConnection
        return cls(self._host, self._port, timeout=self._timeout)

    def request(
        self, method: str, path: str, body: Optional[bytes] = None, headers: Optional[Dict[str, str]] = None
    ) -> Tuple[int, Dict[str, str], bytes]:
        """One HTTP request; returns (status, headers, body). Raises on transport failures only."""
        h = {"Content-Type": "application/json"}
        h.update(headers or {})
        if self._token:
            h["Authorization"] = f"Bearer {self._token}"
        where = f"{method} {self.url}{path}"
        # A kept-alive connection the server closed meanwhile fails on first use: retry once on
        # a fresh one. Only the fresh connection's failure is the server being gone.
        for attempt in (0, 1):
            if self._conn is None:
                self._conn = self._connect()
            try:
                self._conn.request(method, path, body=body, headers=h)
                r = self._conn.getresponse()
                data = r.read()
                return r.status, {k.lower(): v for k, v in r.getheaders()}, data
            except (OSError, http.client.HTTPException) as e:
                self._conn.close()
                self._conn = None
                if attempt == 1:
                    raise RewardServerError(f"reward server {self.url} unreachable ({where}): {e}") from e
        raise AssertionError("unreachable")

    def _json(self, method: str, path: str, payload: Any = None, ok: Sequence[int] = (200,)) -> Dict[str, Any]:
        body = None if payload is None else json.dumps(payload).encode()
        status, _, data = self.request(method, path, body)
        if status not in ok:
            raise RewardServerError(f"reward server {self.url}: {method} {path} answered {status}: {_message(data)}")
        return json.loads(data) if data else {}

    def close(self) -> None:
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    def __getstate__(self) -> Dict[str, Any]:
        # A connection does not travel to another process: each one opens its own.
        d = dict(self.__dict__)
        d["_conn"] = None
        return d

    # -- the model's routes --------------------------------------------------------------------

    def describe(self) -> Dict[str, Any]:
        """``GET /v1/models/NAME``: env, config, and ``observed`` (transitions in its log)."""
        return self._json("GET", f"/v1/models/{self._model_path}")

    def observe(self, obs: np.ndarray, action: np.ndarray, next_obs: np.ndarray, done: np.ndarray) -> Dict[str, Any]:
        """``POST /v1/models/NAME/observe``; returns ``{"observed": B, "total_observed": N}``."""
        payload = {
            "obs": _rows(obs),
            "action": _rows(action),
            "next_obs": _rows(next_obs),
            "done": [int(d) for d in np.asarray(done).reshape(-1)],
        }
        return self._json("POST", f"/v1/models/{self._model_path}/observe", payload)

    def infer(self, obs: np.ndarray, action: np.ndarray, next_obs: np.ndarray, done: np.ndarray) -> np.ndarray:
        """The Open Inference Protocol's ``infer`` with binary tensors; returns the ``reward`` (B,)."""
        arrays = [
            ("obs", np.ascontiguousarray(obs, dtype="<f4")),
            ("action", np.ascontiguousarray(action, dtype="<f4")),
            ("next_obs", np.ascontiguousarray(next_obs, dtype="<f4")),
            ("done", np.ascontiguousarray(np.asarray(done).reshape(-1), dtype="<f4")),
        ]
        b = arrays[0][1].shape[0]
        header = {
            "inputs": [
                {"name": n, "shape": list(a.shape), "datatype": "FP32", "parameters": {"binary_data_size": a.nbytes}}
                for n, a in arrays
            ],
            "outputs": [{"name": "reward", "parameters": {"binary_data": True}}],
        }
        head = json.dumps(header).encode()
        body = head + b"".join(a.tobytes() for _, a in arrays)
        path = f"/v2/models/{self._model_path}/infer"
        status, hdrs, data = self.request("POST", path, body, {"Inference-Header-Content-Length": str(len(head))})
        if status != 200:
            raise RewardServerError(f"reward server {self.url}: POST {path} answered {status}: {_message(data)}")
        n = int(hdrs.get("inference-header-content-length", len(data)))
        reply = json.loads(data[:n])
        out = next((o for o in reply.get("outputs", []) if o.get("name") == "reward"), None)
        if out is None:
            raise RewardServerError(f"reward server {self.url}: the infer reply has no `reward` output")
        size = (out.get("parameters") or {}).get("binary_data_size")
        r = np.frombuffer(data[n : n + size], dtype="<f4") if size is not None else np.asarray(out["data"], np.float32)
        if r.shape != (b,):
            raise RewardServerError(f"reward server {self.url}: {r.size} rewards for {b} transitions")
        return r.astype(np.float32)

    def update(
        self,
        steps: int,
        *,
        prox_steps: Optional[int] = None,
        poll_seconds: float = 0.05,
        timeout: float = 3600.0,
    ) -> Dict[str, Any]:
        """Start an ``update`` job (202) and poll it to its end; returns the finished job.

        With ``prox_steps``, ``steps`` counts the discriminator's steps and ``prox_steps`` the
        proximity's. Raises :class:`RewardServerError` when the job fails, is cancelled or
        outlasts ``timeout``.
        """
        extra = {} if prox_steps is None else {"prox_steps": int(prox_steps)}
        return self._job("update", steps, poll_seconds, timeout, extra)

    def pretrain(self, steps: int, *, poll_seconds: float = 0.05, timeout: float = 3600.0) -> Dict[str, Any]:
        """Start a ``pretrain`` job (202) and poll it to its end; returns the finished job."""
        return self._job("pretrain", steps, poll_seconds, timeout)

    def _job(
        self, kind: str, steps: int, poll_seconds: float, timeout: float, extra: Optional[Dict[str, int]] = None
    ) -> Dict[str, Any]:
        body = {"steps": int(steps), **(extra or {})}
        job = self._json("POST", f"/v1/models/{self._model_path}/{kind}", body, ok=(202,))
        deadline = time.monotonic() + timeout
        while job.get("status") in ("queued", "running"):
            if time.monotonic() > deadline:
                raise RewardServerError(f"reward server {self.url}: {kind} job {job.get('id')} still running after {timeout} s")
            time.sleep(poll_seconds)
            job = self._json("GET", f"/v1/models/{self._model_path}/jobs/{job['id']}")
        if job.get("status") != "succeeded":
            raise RewardServerError(f"reward server {self.url}: {kind} job {job.get('id')} {job.get('status')}: {job.get('error')}")
        return job


def _rows(x: np.ndarray) -> List[List[float]]:
    # float32 -> Python float is exact, and Python prints the shortest repr that reads back to
    # the same double, hence to the same f32 on the server.
    a = np.asarray(x, dtype=np.float32)
    return a.reshape(a.shape[0], -1).tolist()


def _message(data: bytes) -> str:
    try:
        err = json.loads(data).get("error")
    except (ValueError, AttributeError):
        return data[:200].decode(errors="replace")
    if isinstance(err, dict):
        return f"{err.get('code')}: {err.get('message')}"
    return str(err)


# -- envs ------------------------------------------------------------------------------------


class EnvCreator:
    """RLlib's env creator for one MPG id: ``EnvCreator(id)(env_config) -> gymnasium.Env``.

    A module-level class, so that Ray pickles it by reference: unpickling it in an EnvRunner
    imports :mod:`mpg.rllib`, hence :mod:`mpg`, which registers the ids with gymnasium there.
    ``env_config`` holds the env's options (``horizon``, ...).
    """

    def __init__(self, env_id: str) -> None:
        self.env_id = env_id

    def __call__(self, env_config: Optional[Dict[str, Any]] = None) -> gymnasium.Env:
        import mpg  # noqa: F401  (registers the ids in this process)

        return gymnasium.make(self.env_id, **dict(env_config or {}))


def register_envs(ids: Optional[Sequence[str]] = None) -> List[str]:
    """Register MPG ids (default: all) with ``ray.tune.registry.register_env``; returns them."""
    from ray.tune.registry import register_env

    from . import ids as all_ids

    out = list(ids) if ids is not None else all_ids()
    for env_id in out:
        register_env(env_id, EnvCreator(env_id))
    return out


# -- the reward hook -------------------------------------------------------------------------


def episode_transitions(
    episodes: Sequence[Any], to_env_action: Callable[[np.ndarray], np.ndarray]
) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, List[int]]:
    """The transitions of a sample's SingleAgentEpisode chunks, in order.

    Returns ``(obs, action, next_obs, done, lengths)``: ``action`` as the env executed it
    (``to_env_action`` maps RLlib's stored action, which may be normalized and unclipped, to
    that), ``done`` 1 on the last step of an episode that ended (terminated or truncated, as
    :class:`mpg.wrappers.RewardWrapper` counts it), ``lengths`` the steps per chunk.
    """
    obs, act, nxt, done, lengths = [], [], [], [], []
    for ep in episodes:
        n = len(ep)
        lengths.append(n)
        if n == 0:
            continue
        o = np.asarray(ep.get_observations(indices=slice(0, n + 1)), dtype=np.float32).reshape(n + 1, -1)
        a = np.asarray(ep.get_actions(indices=slice(0, n)), dtype=np.float32).reshape(n, -1)
        d = np.zeros(n, np.float32)
        if ep.is_done:
            d[-1] = 1.0
        obs.append(o[:-1])
        nxt.append(o[1:])
        act.append(to_env_action(a))
        done.append(d)
    if not obs:
        return (np.zeros((0, 0), np.float32),) * 3 + (np.zeros(0, np.float32), lengths)  # type: ignore[return-value]
    return np.concatenate(obs), np.concatenate(act), np.concatenate(nxt), np.concatenate(done), lengths


def _action_converter(space: gymnasium.Space, normalize: bool, clip: bool) -> Callable[[np.ndarray], np.ndarray]:
    """What RLlib's module-to-env pipeline does to a stored action before ``env.step``, then the
    env's own clip into its bounds (an MPG env clips; the server refuses an action outside)."""
    if not isinstance(space, gymnasium.spaces.Box):
        return lambda a: a
    from ray.rllib.utils.spaces.space_utils import clip_action, unsquash_action

    low = space.low.reshape(1, -1).astype(np.float32)
    high = space.high.reshape(1, -1).astype(np.float32)

    def convert(a: np.ndarray) -> np.ndarray:
        # RLlib's functions broadcast over the batch, the same element-wise float ops its
        # connector ran on the (num_envs, dim) batch, so the result is the action the env got.
        if normalize:
            a = unsquash_action(a, space)
        elif clip:
            a = clip_action(a, space)
        return np.clip(a, low, high).astype(np.float32)

    return convert


def _rllib_callback_base() -> Type[Any]:
    from ray.rllib.callbacks.callbacks import RLlibCallback

    return RLlibCallback


try:  # RLlib is optional: the class exists only where it can be used.
    _Base: Type[Any] = _rllib_callback_base()
except ImportError:  # pragma: no cover - exercised without ray installed
    _Base = object


class MPGRewardCallback(_Base):  # type: ignore[misc, valid-type]
    """Replaces every sampled reward by the MPG reward of ``mpg serve`` (see the module doc).

    Configure it with :func:`reward_callback` (which sets the class attributes below on a
    subclass). After each batch, ``self.last_batch`` holds the batch's transitions, the rewards
    written into the episodes, and the server's ``observe`` reply, for subclasses that audit.
    Evaluation EnvRunners are left alone (their episodes keep the env's reward and are not
    observed).
    """

    url: str = ""
    model: str = ""
    token: Optional[str] = None
    update_steps: int = 1
    timeout: float = 60.0

    def __init__(self) -> None:
        super().__init__()
        if not self.url or not self.model:
            raise RewardServerError("MPGRewardCallback needs a server URL and a model: use mpg.rllib.reward_callback(url, model)")
        self.client = RewardClient(self.url, self.model, token=self.token, timeout=self.timeout)
        self.last_batch: Optional[Dict[str, Any]] = None
        self._convert: Optional[Callable[[np.ndarray], np.ndarray]] = None
        self._observed_at_start: Optional[int] = None
        self._updates = 0

    # EnvRunner side ---------------------------------------------------------------------------

    def on_sample_end(self, *, env_runner: Any = None, metrics_logger: Any = None, samples: Any = None, **kwargs: Any) -> None:
        if env_runner is None or getattr(env_runner.config, "in_evaluation", False):
            return
        t0 = time.perf_counter()
        if self._convert is None:
            cfg = env_runner.config
            space = env_runner.env.single_action_space if hasattr(env_runner.env, "single_action_space") else env_runner.env.action_space
            self._convert = _action_converter(space, bool(cfg.normalize_actions), bool(cfg.clip_actions))
        obs, act, nxt, done, lengths = episode_transitions(samples, self._convert)
        if done.size == 0:
            return
        reply = self.client.observe(obs, act, nxt, done)
        if reply.get("observed") != done.size:
            raise RewardServerError(f"reward server {self.client.url}: observed {reply.get('observed')} of {done.size} transitions")
        rewards = self.client.infer(obs, act, nxt, done)
        at = 0
        for ep, n in zip(samples, lengths):
            if n:
                ep.set_rewards(new_data=rewards[at : at + n], at_indices=slice(0, n))
                at += n
        dt = time.perf_counter() - t0
        self.last_batch = {"obs": obs, "action": act, "next_obs": nxt, "done": done, "reward": rewards, "observe": reply, "seconds": dt}
        if metrics_logger is not None:
            metrics_logger.log_value("mpg_reward_seconds", dt, reduce="sum")
            metrics_logger.log_value("mpg_reward_transitions", int(done.size), reduce="sum")
            metrics_logger.log_value("mpg_reward_sum", float(rewards.sum()), reduce="sum")
            metrics_logger.log_value("mpg_reward_requests", 2, reduce="sum")

    # Driver side ------------------------------------------------------------------------------

    def on_algorithm_init(self, *, algorithm: Any = None, metrics_logger: Any = None, **kwargs: Any) -> None:
        # Fail before any sampling when the server or the model is not there.
        info = self.client.describe()
        self._observed_at_start = int(info["observed"])

    def on_train_result(self, *, algorithm: Any = None, metrics_logger: Any = None, result: Optional[Dict[str, Any]] = None, **kwargs: Any) -> None:
        if result is None:
            return
        t0 = time.perf_counter()
        # Every transition RLlib sampled must be in the server's log before the reward trains
        # on it: a mismatch means some batch kept the env's rewards.
        sampled = int(_get(result, ("env_runners", "num_env_steps_sampled_lifetime")) or 0)
        observed = int(self.client.describe()["observed"]) - int(self._observed_at_start or 0)
        if observed != sampled:
            raise RewardServerError(
                f"reward server {self.client.url}: RLlib sampled {sampled} transitions, the model `{self.model}` logged {observed}"
            )
        job = self.client.update(self.update_steps)
        self._updates += 1
        result["mpg_reward"] = {
            "update_seconds": time.perf_counter() - t0,
            "updates": self._updates,
            "observed": observed,
            "update_job": job.get("id"),
            "stats": job.get("stats"),
        }


def _get(d: Dict[str, Any], path: Tuple[str, ...]) -> Any:
    for k in path:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def reward_callback(
    url: str,
    model: str,
    *,
    update_steps: int = 1,
    token: Optional[str] = None,
    timeout: float = 60.0,
    base: Type[MPGRewardCallback] = MPGRewardCallback,
) -> Type[MPGRewardCallback]:
    """An :class:`MPGRewardCallback` subclass bound to ``url``/``model``, for ``config.callbacks``.

    RLlib instantiates callbacks without arguments in every process, so the settings travel as
    class attributes (Ray pickles the subclass by value). ``update_steps``: the reward's update
    steps per training iteration; ``base``: a subclass of :class:`MPGRewardCallback` to bind.
    """
    if _Base is object:
        raise ImportError("mpg.rllib.reward_callback needs ray[rllib] (pip install 'ray[rllib]==2.61.0')")
    if isinstance(update_steps, bool) or not isinstance(update_steps, int) or update_steps < 1:
        raise ValueError(f"update_steps must be a positive int, got {update_steps!r}")
    RewardClient(url, model)  # the URL's shape is checked here, on the driver
    attrs = {"url": url, "model": model, "token": token, "update_steps": update_steps, "timeout": timeout}
    return type(base.__name__, (base,), attrs)
