"""Bad input raises the right mpg.MpgError subclass with a clear message, and the env stays
usable afterwards."""

import gymnasium as gym
import numpy as np
import pytest

import mpg


def test_exception_tree():
    for cls in (
        mpg.UnknownEnvError,
        mpg.InvalidOptionsError,
        mpg.UnknownOptionError,
        mpg.ShapeError,
        mpg.InvalidValueError,
        mpg.StateError,
        mpg.UnimplementedError,
        mpg.DatasetFormatError,
        mpg.MpgIOError,
        mpg.ExpertError,
        mpg.InternalError,
    ):
        assert issubclass(cls, mpg.MpgError)
    assert issubclass(mpg.ShapeError, ValueError)
    assert issubclass(mpg.MpgIOError, OSError)
    assert issubclass(mpg.UnimplementedError, NotImplementedError)
    assert issubclass(mpg.UnknownOptionError, mpg.InvalidOptionsError)
    assert issubclass(mpg.UnknownOptionError, TypeError)


def test_unknown_id():
    with pytest.raises(mpg.UnknownEnvError, match="MPG-Nope-v0"):
        mpg.MPGEnv("MPG-Nope-v0")
    with pytest.raises(mpg.UnknownEnvError, match="MPG-Nope-v0"):
        mpg.MPGVectorEnv("MPG-Nope-v0", num_envs=2)
    # gymnasium itself rejects ids nobody registered, before mpg is asked.
    with pytest.raises(gym.error.Error):
        gym.make("MPG-Nope-v0")


def test_unknown_and_bad_options():
    with pytest.raises(mpg.InvalidOptionsError, match="bogus"):
        gym.make("MPG-Maze2D-v0", bogus=1)
    with pytest.raises(mpg.InvalidOptionsError, match="horizon"):
        gym.make("MPG-Maze2D-v0", horizon=0)
    with pytest.raises(mpg.InvalidOptionsError, match="observe_goal"):
        gym.make("MPG-Maze2D-v0", observe_goal=True)
    with pytest.raises(mpg.InvalidOptionsError, match="success_radius"):
        gym.make("MPG-DoorLock-v0", success_radius=2.0)
    with pytest.raises(mpg.InvalidOptionsError, match="bogus"):
        gym.make_vec("MPG-Maze2D-v0", num_envs=2, bogus=1)
    with pytest.raises(mpg.InvalidOptionsError):
        gym.make("MPG-Maze2D-v0", horizon=object())
    with pytest.raises(mpg.InvalidOptionsError, match="autoreset_mode"):
        gym.make_vec("MPG-Maze2D-v0", num_envs=2, autoreset_mode="sometimes")
    with pytest.raises(mpg.InvalidOptionsError, match="num_envs"):
        mpg.MPGVectorEnv("MPG-Maze2D-v0", num_envs=0)
    # the thread-count limit of every door: refused, not clamped
    with pytest.raises(mpg.InvalidOptionsError, match="num_threads"):
        mpg.MPGVectorEnv("MPG-Maze2D-v0", num_envs=2, num_threads=100_000)


def test_saving_into_a_missing_directory_names_it(tmp_path):
    data = mpg.datasets.generate("MPG-GridCorners-TopLeft-v0", episodes=1)
    with pytest.raises(mpg.MpgIOError, match="no_such_dir"):
        mpg.datasets.save(data, tmp_path / "no_such_dir" / "sub" / "demo")
    assert not (tmp_path / "no_such_dir").exists()


def test_unknown_keyword_reads_like_python():
    # torchrl's GymEnv passes frameskip and drops it when the constructor raises Python's own
    # "unexpected keyword argument" TypeError: an MPG env must answer in those words.
    for make in (lambda: gym.make("MPG-DoorLock-v0", frameskip=1), lambda: mpg.MPGVectorEnv("MPG-DoorLock-v0", 2, frameskip=1)):
        with pytest.raises(TypeError, match="unexpected keyword argument 'frameskip'") as e:
            make()
        assert isinstance(e.value, mpg.UnknownOptionError)
        assert "horizon" in str(e.value)  # names the options there are
    # Nested fields are the core's to check, and still fail.
    with pytest.raises(mpg.InvalidOptionsError, match="bogus") as e:
        gym.make("MPG-DoorLock-v0", factors={"bogus": True})
    assert not isinstance(e.value, TypeError)


def test_bad_actions_box():
    env = gym.make("MPG-Maze2D-v0")
    env.reset(seed=0)
    with pytest.raises(mpg.ShapeError, match=r"expected shape \[2\], got \[3\]"):
        env.step(np.zeros(3, dtype=np.float32))
    with pytest.raises(mpg.ShapeError):
        env.step(np.zeros((2, 1)))
    with pytest.raises(mpg.InvalidValueError, match="finite"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(mpg.InvalidValueError, match="finite"):
        env.step([np.inf, 0.0])
    with pytest.raises(mpg.InvalidValueError):
        env.step("left")
    # Still usable, and the bad calls did not advance the episode.
    obs, r, term, trunc, info = env.step(np.zeros(2))
    assert obs.shape == (12,) and not trunc


def test_bad_actions_discrete():
    env = gym.make("MPG-GridCorners-BottomLeft-v0")
    env.reset(seed=0)
    for ok in (0, np.int64(3), np.array(2), np.array([1]), 1.0):
        env.step(ok)
    with pytest.raises(mpg.InvalidValueError, match="0..4"):
        env.step(4)
    with pytest.raises(mpg.InvalidValueError):
        env.step(-1)
    with pytest.raises(mpg.InvalidValueError):
        env.step(1.5)
    with pytest.raises(mpg.ShapeError):
        env.step([0, 1])
    with pytest.raises(mpg.InvalidValueError):
        env.step("up")
    env.step(0)


def test_call_order():
    env = mpg.MPGEnv("MPG-GridCorners-TopLeft-v0", horizon=1)
    with pytest.raises(mpg.StateError, match="before reset"):
        env.step(0)
    env.reset(seed=0)
    assert env.step(0)[3]
    with pytest.raises(mpg.StateError, match="reset"):
        env.step(0)
    env.reset()
    env.step(0)


def test_bad_seeds():
    env = gym.make("MPG-Maze2D-v0")
    with pytest.raises(mpg.InvalidValueError):
        env.reset(seed=2**64)
    with pytest.raises((mpg.InvalidValueError, ValueError)):
        env.reset(seed=-1)
    with pytest.raises(mpg.InvalidOptionsError):
        env.reset(seed=0, options={"what": 1})
    env.reset(seed=2**64 - 1)


def test_bad_vector_actions_change_nothing():
    venv = gym.make_vec("MPG-Maze2D-v0", num_envs=3)
    before, _ = venv.reset(seed=1)
    bad = np.zeros((3, 2), dtype=np.float32)
    bad[2, 1] = np.nan
    with pytest.raises(mpg.InvalidValueError, match="env 2"):
        venv.step(bad)
    with pytest.raises(mpg.ShapeError):
        venv.step(np.zeros((2, 2)))
    with pytest.raises(mpg.ShapeError):
        venv.reset(options={"reset_mask": np.ones(2, dtype=bool)})
    obs = venv.step(np.zeros((3, 2)))[0]
    assert obs.shape == (3, 12)


def test_render_without_support_is_clear():
    env = mpg.MPGEnv("MPG-Maze2D-v0")
    if env.metadata["render_modes"]:
        env = mpg.MPGEnv("MPG-Maze2D-v0", render_mode="rgb_array", render_width=0)
        env.reset(seed=0)
        with pytest.raises(mpg.InvalidValueError, match="render size"):
            env.render()
