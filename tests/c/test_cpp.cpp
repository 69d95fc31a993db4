// C++17 tests of the RAII wrapper: expert rollout, batched stepping, datasets, the reward
// plugin, exceptions carrying the status.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <string>

#include "mpg.h"
#include "mpg.hpp"

static int failures = 0;
#define CHECK(c)                                                             \
    do {                                                                     \
        if (!(c)) {                                                          \
            std::fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #c); \
            ++failures;                                                      \
        }                                                                    \
    } while (0)

int main(int argc, char **argv) {
    const std::string tmp = argc > 1 ? argv[1] : ".";
    CHECK(mpg::abi_major() == MPG_ABI_VERSION_MAJOR);
    CHECK(mpg::registry_ids().size() >= 9);

    mpg::Env env("MPG-Maze2D-Red-v0", R"({"terminate_on_success": true})");
    mpg::Policy expert(env);
    auto obs = env.reset(5);
    expert.reset(5);
    bool solved = false;
    for (int t = 0; t < 1500 && !solved; ++t) {
        auto s = env.step(expert.act(obs));
        obs = s.obs;
        solved = s.info.success;
        if (s.info.terminated || s.info.truncated) break;
    }
    CHECK(solved);

    try {
        mpg::Env bad("MPG-Nope-v0");
        CHECK(false);
    } catch (const mpg::Error &e) {
        CHECK(e.status() == MPG_STATUS_UNKNOWN_ID);
        CHECK(std::string(e.what()).find("MPG-Nope-v0") != std::string::npos);
    }
    try {
        env.reset(0);
        env.step({std::numeric_limits<float>::quiet_NaN(), 0.0f});
        CHECK(false);
    } catch (const mpg::Error &e) {
        CHECK(e.status() == MPG_STATUS_INVALID_ARGUMENT);
    }

    mpg::VecEnv v("MPG-GridCorners-TopLeft-v0", 16, R"({"horizon": 4})");
    v.reset(0);
    std::vector<float> actions(16, 0.0f);
    for (int t = 0; t < 4; ++t) v.step(actions);
    for (size_t i = 0; i < v.size(); ++i) CHECK(v.truncated[i]);
    mpg::VecEnv moved = std::move(v);  // move-only handles
    moved.step(actions);               // NEXT_STEP: this step resets every env
    CHECK(moved.rewards[0] == 0.0f);

    // Datasets: generate, save, load, read an episode; errors carry their status.
    auto demos = mpg::Dataset::generate("MPG-GridCorners-BottomLeft-v0", 2, 0);
    CHECK(demos.size() == 2 && demos.dims().obs_dim == 3 && demos.dims().act_dim == 1);
    demos.save(tmp + "/cpp_demos");
    auto back = mpg::Dataset::load(tmp + "/cpp_demos");
    auto e0 = demos.episode(0), b0 = back.episode(0);
    CHECK(!e0.obs.empty() && e0.obs == b0.obs && e0.actions == b0.actions && e0.seed == b0.seed);
    CHECK(e0.obs.size() == e0.next_obs.size() && e0.obs.size() == 3 * e0.actions.size());
    try {
        demos.episode(2);
        CHECK(false);
    } catch (const mpg::Error &e) {
        CHECK(e.status() == MPG_STATUS_INVALID_ARGUMENT);
    }
    try {
        mpg::Dataset::load(tmp + "/no_such_demos");
        CHECK(false);
    } catch (const mpg::Error &e) {
        CHECK(e.status() == MPG_STATUS_IO);
    }

    // The reward plugin: pretrain, observe, update, score, checkpoint, attach to a VecEnv.
    auto pool = mpg::Dataset::generate("MPG-GridCorners-TopRight-v0", 4, 100);
    const char *small = R"({"hidden": 32, "lstm_hidden": 16, "demo_len": 8, "batch_size": 32})";
    mpg::Reward reward("mpg", "MPG-GridCorners-BottomLeft-v0", demos, &pool, 0, small);
    CHECK(reward.pretrain(3).disc_steps == 3);
    try {
        reward.pretrain(0);
        CHECK(false);
    } catch (const mpg::Error &e) {
        CHECK(e.status() == MPG_STATUS_INVALID_ARGUMENT);
    }
    reward.observe(e0.obs, e0.actions, e0.next_obs, std::vector<float>(e0.actions.size(), 0.0f));
    CHECK(reward.update(2).policy_transitions == e0.actions.size());
    {
        auto st = reward.update_steps(0, 4);
        CHECK(st.disc_steps == 0 && st.prox_steps == 4);
    }
    auto sc = reward.score(e0.obs, e0.actions, e0.next_obs, std::vector<float>(e0.actions.size(), 0.0f));
    CHECK(sc.rewards.size() == e0.actions.size());
    for (float d : sc.discriminator) CHECK(d >= 0.0f && d <= 1.0f);
    reward.save(tmp + "/cpp_reward");
    auto loaded = mpg::Reward::load(tmp + "/cpp_reward");
    auto sc2 = loaded.score(e0.obs, e0.actions, e0.next_obs, std::vector<float>(e0.actions.size(), 0.0f));
    CHECK(sc2.rewards == sc.rewards);
    try {
        mpg::Reward bad("mpg", "MPG-GridCorners-BottomLeft-v0", demos, nullptr, 0, "[32]");
        CHECK(false);
    } catch (const mpg::Error &e) {
        CHECK(e.status() == MPG_STATUS_INVALID_OPTIONS);
        CHECK(std::string(e.what()).find("object") != std::string::npos);
    }
    mpg::VecEnv scored("MPG-GridCorners-BottomLeft-v0", 2);
    scored.set_reward(loaded);
    scored.reset(0);
    scored.step({0.0f, 1.0f});
    CHECK(scored.learned_rewards().size() == 2);
    CHECK(!scored.final_obs().was_reset[0]);
    scored.clear_reward();
    try {
        scored.learned_rewards();
        CHECK(false);
    } catch (const mpg::Error &e) {
        CHECK(e.status() == MPG_STATUS_INVALID_STATE);
    }
    CHECK(mpg::registry_spec_json("MPG-Maze2D-v0").find("MPG-Maze2D-v0") != std::string::npos);
    CHECK(env.info_keys().size() == env.dims().info_dim);

    if (failures) {
        std::fprintf(stderr, "%d C++ check(s) failed\n", failures);
        return 1;
    }
    std::printf("C++ tests: all checks passed\n");
    return 0;
}
