// mpg.hpp: a header-only C++17 wrapper of the MPG C ABI (mpg.h).
//
// RAII handles (move-only), std::vector buffers, and exceptions that carry the status and the
// library's message. Every call checks its status; nothing here can overflow a buffer.
//
//   mpg::Env env("MPG-Maze2D-v0");
//   auto obs = env.reset(7);
//   auto step = env.step({0.5f, 0.0f});   // step.obs, step.info.reward, .terminated, ...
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
    size_t n = 0;
    mpg_last_error_message(nullptr, 0, &n);
    std::string s(n + 1, '\0');
    mpg_last_error_message(&s[0], s.size(), &n);
    s.resize(n);
    return s;
}
inline void check(MpgStatus s) {
    if (s != MPG_STATUS_OK) throw Error(s, last_error());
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
}  // namespace detail

/// The ABI major version this library implements (compare with MPG_ABI_VERSION_MAJOR).
inline uint32_t abi_major() { return mpg_abi_version() >> 16; }

/// Every registered environment id.
inline std::vector<std::string> registry_ids() {
    std::vector<std::string> ids;
    for (size_t i = 0; i < mpg_registry_len(); ++i) {
        size_t n = 0;
        mpg_registry_id(i, nullptr, 0, &n);
        std::string s(n + 1, '\0');
        detail::check(mpg_registry_id(i, &s[0], s.size(), &n));
        s.resize(n);
        ids.push_back(std::move(s));
    }
    return ids;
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
    std::vector<float> reset(uint64_t seed) {
        std::vector<float> obs(dims_.obs_dim);
        detail::check(mpg_env_reset(h_.get(), seed, obs.data(), obs.size()));
        return obs;
    }
    Step step(const std::vector<float> &action) {
        Step s{std::vector<float>(dims_.obs_dim), MpgStepInfo{}};
        detail::check(mpg_env_step(h_.get(), action.data(), action.size(), s.obs.data(), s.obs.size(), &s.info));
        return s;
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
        terminated.reset(new bool[n_]());
        truncated.reset(new bool[n_]());
        success.reset(new bool[n_]());
    }
    size_t size() const noexcept { return n_; }
    void reset(uint64_t seed) { detail::check(mpg_vec_env_reset(h_.get(), seed, obs.data(), obs.size())); }
    void step(const std::vector<float> &actions) {
        detail::check(mpg_vec_env_step(h_.get(), actions.data(), actions.size(), obs.data(), obs.size(),
                                       rewards.data(), terminated.get(), truncated.get(), success.get(), n_));
    }
    /// Outputs of the last reset or step, one row per env.
    std::vector<float> obs, rewards;
    std::unique_ptr<bool[]> terminated, truncated, success;

private:
    using Handle = detail::Handle<MpgVecEnv, mpg_vec_env_free>;
    Handle h_;
    size_t n_ = 0, obs_dim_ = 0, act_dim_ = 0;
};

}  // namespace mpg

#endif  // MPG_HPP
