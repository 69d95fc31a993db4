// mpg.hpp: a header-only C++17 wrapper of the whole MPG C ABI (mpg.h).
//
// RAII handles (move-only) for envs, policies, VecEnvs, datasets and reward models;
// std::vector buffers sized from the handles' own dimensions; and exceptions (mpg::Error) that
// carry the status and the library's message. Every call checks its status; nothing here can
// overflow a buffer.
//
//   mpg::Env env("MPG-Maze2D-v0");
//   auto obs = env.reset(7);
//   auto step = env.step({0.5f, 0.0f});   // step.obs, step.info.reward, .terminated, ...
//
//   auto demos = mpg::Dataset::generate("MPG-GridCorners-BottomLeft-v0", 5, 0);
//   mpg::Reward reward("mpg", "MPG-GridCorners-BottomLeft-v0", demos, nullptr, 0);
//   reward.pretrain(100);
//
// examples/cpp/reward_loop.cpp is a whole learner's loop: collect with a VecEnv, score with
// the reward, update it.
#ifndef MPG_HPP
#define MPG_HPP

#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "mpg.h"

namespace mpg {

/// A failed call: the status code and the library's message.
class Error : public std::runtime_error {
public:
    Error(MpgStatus status, const std::string &message)
        : std::runtime_error(message), status_(status) {}
    /// The status the call returned.
    MpgStatus status() const noexcept { return status_; }

private:
    MpgStatus status_;
};

namespace detail {
inline std::string last_error() {
    // A message never exceeds MPG_ERROR_MESSAGE_MAX bytes with its NUL.
    std::string s(MPG_ERROR_MESSAGE_MAX, '\0');
    size_t n = 0;
    mpg_last_error_message(&s[0], s.size(), &n);
    s.resize(n < s.size() ? n : s.size() - 1);
    return s;
}
inline void check(MpgStatus s) {
    if (s != MPG_STATUS_OK) throw Error(s, last_error());
}
/// A string output: ask for its length, then fill a buffer of that size.
template <class F>
std::string get_string(F &&fill) {
    size_t n = 0;
    MpgStatus s = fill(static_cast<char *>(nullptr), size_t{0}, &n);
    if (s != MPG_STATUS_OK && s != MPG_STATUS_BUFFER_TOO_SMALL) check(s);
    std::string out(n + 1, '\0');
    check(fill(&out[0], out.size(), &n));
    out.resize(n);
    return out;
}
template <class T, void (*Free)(T *)>
class Handle {
public:
    Handle() = default;
    explicit Handle(T *p) : p_(p) {}
    Handle(const Handle &) = delete;
    Handle &operator=(const Handle &) = delete;
    Handle(Handle &&o) noexcept : p_(std::exchange(o.p_, nullptr)) {}
    Handle &operator=(Handle &&o) noexcept {
        if (this != &o) {
            Free(p_);
            p_ = std::exchange(o.p_, nullptr);
        }
        return *this;
    }
    ~Handle() { Free(p_); }
    T *get() const noexcept { return p_; }

private:
    T *p_ = nullptr;
};
/// `n` flags (bool has no std::vector<bool>::data()).
using Flags = std::unique_ptr<bool[]>;
inline Flags flags(size_t n) { return Flags(new bool[n]()); }
}  // namespace detail

/// The ABI major version this library implements (compare with MPG_ABI_VERSION_MAJOR).
inline uint32_t abi_major() { return mpg_abi_version() >> 16; }

/// The library's version string.
inline std::string version() { return mpg_version(); }

/// Every registered environment id.
inline std::vector<std::string> registry_ids() {
    std::vector<std::string> ids;
    for (size_t i = 0; i < mpg_registry_len(); ++i) {
        ids.push_back(detail::get_string(
            [i](char *b, size_t l, size_t *n) { return mpg_registry_id(i, b, l, n); }));
    }
    return ids;
}

/// The JSON spec of `id` made with `options_json`: spaces, horizon, info keys, metadata.
inline std::string registry_spec_json(const std::string &id, const std::string &options_json = "") {
    return detail::get_string([&](char *b, size_t l, size_t *n) {
        return mpg_registry_spec_json(id.c_str(), options_json.c_str(), b, l, n);
    });
}

/// The result of one step.
struct Step {
    std::vector<float> obs;
    MpgStepInfo info;
};

/// One environment.
class Env {
public:
    explicit Env(const std::string &id, const std::string &options_json = "") {
        MpgEnv *p = nullptr;
        detail::check(mpg_env_new(id.c_str(), options_json.c_str(), &p));
        h_ = Handle(p);
        detail::check(mpg_env_dims(h_.get(), &dims_));
    }
    const MpgEnvDims &dims() const noexcept { return dims_; }
    /// The env's spec as JSON.
    std::string spec_json() const {
        return detail::get_string(
            [this](char *b, size_t l, size_t *n) { return mpg_env_spec_json(h_.get(), b, l, n); });
    }
    std::vector<float> reset(uint64_t seed) {
        std::vector<float> obs(dims_.obs_dim);
        detail::check(mpg_env_reset(h_.get(), seed, obs.data(), obs.size()));
        return obs;
    }
    /// Reset continuing the env's random stream.
    std::vector<float> reset_unseeded() {
        std::vector<float> obs(dims_.obs_dim);
        detail::check(mpg_env_reset_unseeded(h_.get(), obs.data(), obs.size()));
        return obs;
    }
    Step step(const std::vector<float> &action) {
        Step s{std::vector<float>(dims_.obs_dim), MpgStepInfo{}};
        detail::check(mpg_env_step(h_.get(), action.data(), action.size(), s.obs.data(), s.obs.size(), &s.info));
        return s;
    }
    /// The extra info values of the last step (named by info_keys()).
    std::vector<float> info() const {
        std::vector<float> v(dims_.info_dim);
        detail::check(mpg_env_info(h_.get(), v.data(), v.size()));
        return v;
    }
    std::vector<std::string> info_keys() const {
        std::vector<std::string> keys;
        for (size_t i = 0; i < dims_.info_dim; ++i) {
            keys.push_back(detail::get_string(
                [&](char *b, size_t l, size_t *n) { return mpg_env_info_key(h_.get(), i, b, l, n); }));
        }
        return keys;
    }
    /// The current state drawn as `width * height` RGB pixels, row-major from the top left.
    std::vector<uint8_t> render_rgb(uint32_t width, uint32_t height) const {
        std::vector<uint8_t> rgb(size_t{width} * height * 3);
        detail::check(mpg_env_render_rgb(h_.get(), width, height, rgb.data(), rgb.size()));
        return rgb;
    }
    MpgEnv *raw() const noexcept { return h_.get(); }

private:
    using Handle = detail::Handle<MpgEnv, mpg_env_free>;
    Handle h_;
    MpgEnvDims dims_{};
};

/// A policy for an env: its scripted expert, or random actions.
class Policy {
public:
    explicit Policy(const Env &env, bool random = false) : act_dim_(env.dims().act_dim) {
        MpgPolicy *p = nullptr;
        detail::check(mpg_policy_new(env.raw(), random, &p));
        h_ = Handle(p);
    }
    void reset(uint64_t seed) { detail::check(mpg_policy_reset(h_.get(), seed)); }
    std::vector<float> act(const std::vector<float> &obs) {
        std::vector<float> a(act_dim_);
        detail::check(mpg_policy_act(h_.get(), obs.data(), obs.size(), a.data(), a.size()));
        return a;
    }

private:
    using Handle = detail::Handle<MpgPolicy, mpg_policy_free>;
    Handle h_;
    size_t act_dim_;
};

/// One episode of a dataset, copied out.
struct Episode {
    std::vector<float> obs, actions, next_obs;
    /// The reset seed that produced it.
    uint64_t seed = 0;
};

/// Expert demonstrations: generated, loaded, saved, read. Immutable once made.
class Dataset {
public:
    /// `episodes` successful expert episodes of `id` (attempt `j` uses seed `seed + j`).
    static Dataset generate(const std::string &id, size_t episodes, uint64_t seed,
                            const std::string &options_json = "") {
        MpgDataset *p = nullptr;
        detail::check(mpg_dataset_generate(id.c_str(), options_json.c_str(), episodes, seed, &p));
        return Dataset(p);
    }
    /// Load `DIR/NAME` (`.npz` + `.json`) with full validation.
    static Dataset load(const std::string &path) {
        MpgDataset *p = nullptr;
        detail::check(mpg_dataset_load(path.c_str(), &p));
        return Dataset(p);
    }
    /// Save as `path.npz` + `path.json`, atomically, into a directory that exists.
    void save(const std::string &path) const { detail::check(mpg_dataset_save(h_.get(), path.c_str())); }
    const MpgDatasetDims &dims() const noexcept { return dims_; }
    size_t size() const noexcept { return dims_.num_episodes; }
    Episode episode(size_t index) const {
        size_t len = 0;
        Episode e;
        detail::check(mpg_dataset_episode_len(h_.get(), index, &len, &e.seed));
        e.obs.resize(len * dims_.obs_dim);
        e.next_obs.resize(len * dims_.obs_dim);
        e.actions.resize(len * dims_.act_dim);
        detail::check(mpg_dataset_episode_read(h_.get(), index, e.obs.data(), e.obs.size(), e.actions.data(),
                                               e.actions.size(), e.next_obs.data(), e.next_obs.size()));
        return e;
    }
    const MpgDataset *raw() const noexcept { return h_.get(); }

private:
    explicit Dataset(MpgDataset *p) : h_(p) { detail::check(mpg_dataset_dims(h_.get(), &dims_)); }
    using Handle = detail::Handle<MpgDataset, mpg_dataset_free>;
    Handle h_;
    MpgDatasetDims dims_{};
};

/// Every component of a batch's scores, one value per transition.
struct Scores {
    std::vector<float> rewards, discriminator, proximity, proximity_next;
};

/// A learned reward model (MPG or a baseline): pretrain on demos, observe policy transitions,
/// update, score. Batches are row-major: `n` rows of obs, actions, next obs, and `n` dones.
class Reward {
public:
    /// A model of `method` for `env_id` on the target demos and the multi-task pool (may be
    /// null), with hyperparameters as JSON ("" for the paper's defaults).
    Reward(const std::string &method, const std::string &env_id, const Dataset &target, const Dataset *pool,
           uint64_t seed, const std::string &config_json = "") {
        MpgReward *p = nullptr;
        detail::check(mpg_reward_new(method.c_str(), env_id.c_str(), config_json.c_str(), target.raw(),
                                     pool ? pool->raw() : nullptr, seed, &p));
        h_ = Handle(p);
    }
    /// Load a checkpoint saved by save().
    static Reward load(const std::string &dir) {
        MpgReward *p = nullptr;
        detail::check(mpg_reward_load(dir.c_str(), &p));
        return Reward(p);
    }
    void save(const std::string &dir) const { detail::check(mpg_reward_save(h_.get(), dir.c_str())); }
    MpgRewardStats pretrain(size_t steps) {
        MpgRewardStats st{};
        detail::check(mpg_reward_pretrain(h_.get(), steps, &st));
        return st;
    }
    void observe(const std::vector<float> &obs, const std::vector<float> &actions,
                 const std::vector<float> &next_obs, const std::vector<float> &dones) {
        detail::check(mpg_reward_observe(h_.get(), obs.data(), obs.size(), actions.data(), actions.size(),
                                         next_obs.data(), next_obs.size(), dones.data(), dones.size()));
    }
    MpgRewardStats update(size_t steps) {
        MpgRewardStats st{};
        detail::check(mpg_reward_update(h_.get(), steps, &st));
        return st;
    }
    /// Separate discriminator and proximity step counts (each 0..=100000, not both 0).
    MpgRewardStats update_steps(size_t disc_steps, size_t prox_steps) {
        MpgRewardStats st{};
        detail::check(mpg_reward_update_steps(h_.get(), disc_steps, prox_steps, &st));
        return st;
    }
    Scores score(const std::vector<float> &obs, const std::vector<float> &actions,
                 const std::vector<float> &next_obs, const std::vector<float> &dones) const {
        const size_t n = dones.size();
        Scores s{std::vector<float>(n), std::vector<float>(n), std::vector<float>(n), std::vector<float>(n)};
        detail::check(mpg_reward_score(h_.get(), obs.data(), obs.size(), actions.data(), actions.size(),
                                       next_obs.data(), next_obs.size(), dones.data(), n, s.rewards.data(),
                                       s.discriminator.data(), s.proximity.data(), s.proximity_next.data()));
        return s;
    }
    const MpgReward *raw() const noexcept { return h_.get(); }

private:
    explicit Reward(MpgReward *p) : h_(p) {}
    using Handle = detail::Handle<MpgReward, mpg_reward_free>;
    Handle h_;
};

/// N envs stepped together on the library's thread pool.
class VecEnv {
public:
    VecEnv(const std::string &id, size_t num_envs, const std::string &options_json = "",
           MpgVecEnvConfig config = mpg_vec_env_config_default()) {
        MpgVecEnv *p = nullptr;
        detail::check(mpg_vec_env_new(id.c_str(), options_json.c_str(), num_envs, &config, &p));
        h_ = Handle(p);
        detail::check(mpg_vec_env_dims(h_.get(), &n_, &obs_dim_, &act_dim_));
        obs.resize(n_ * obs_dim_);
        rewards.resize(n_);
        terminated = detail::flags(n_);
        truncated = detail::flags(n_);
        success = detail::flags(n_);
    }
    size_t size() const noexcept { return n_; }
    size_t obs_dim() const noexcept { return obs_dim_; }
    size_t act_dim() const noexcept { return act_dim_; }
    void reset(uint64_t seed) { detail::check(mpg_vec_env_reset(h_.get(), seed, obs.data(), obs.size())); }
    /// Reset the envs where `mask[i]` (`size()` flags), continuing their random streams.
    void reset_masked(const bool *mask, size_t mask_len) {
        detail::check(mpg_vec_env_reset_masked(h_.get(), mask, mask_len, obs.data(), obs.size()));
    }
    void step(const std::vector<float> &actions) {
        detail::check(mpg_vec_env_step(h_.get(), actions.data(), actions.size(), obs.data(), obs.size(),
                                       rewards.data(), terminated.get(), truncated.get(), success.get(), n_));
    }
    /// After a step: SAME_STEP's last observations of the episodes that ended (`has_final`),
    /// NEXT_STEP's autoreset flags (`was_reset`).
    struct Final {
        std::vector<float> obs;
        detail::Flags has_final, was_reset;
    };
    Final final_obs() const {
        Final f{std::vector<float>(n_ * obs_dim_), detail::flags(n_), detail::flags(n_)};
        detail::check(mpg_vec_env_final_obs(h_.get(), f.obs.data(), f.obs.size(), f.has_final.get(),
                                            f.was_reset.get(), n_));
        return f;
    }
    /// Score every step's transitions with `reward` from now on (the VecEnv keeps its own
    /// reference, and sees later updates made through `reward`).
    void set_reward(const Reward &reward) { detail::check(mpg_vec_env_set_reward(h_.get(), reward.raw())); }
    void clear_reward() { detail::check(mpg_vec_env_set_reward(h_.get(), nullptr)); }
    /// The learned rewards of the last step (requires set_reward()).
    std::vector<float> learned_rewards() const {
        std::vector<float> r(n_);
        detail::check(mpg_vec_env_learned_rewards(h_.get(), r.data(), r.size()));
        return r;
    }
    /// Outputs of the last reset or step, one row per env.
    std::vector<float> obs, rewards;
    detail::Flags terminated, truncated, success;

private:
    using Handle = detail::Handle<MpgVecEnv, mpg_vec_env_free>;
    Handle h_;
    size_t n_ = 0, obs_dim_ = 0, act_dim_ = 0;
};

}  // namespace mpg

#endif  // MPG_HPP
