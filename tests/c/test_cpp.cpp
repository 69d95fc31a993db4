// C++17 tests of the RAII wrapper: expert rollout, batched stepping, exceptions.
#include <cmath>
#include <cstdio>
#include <limits>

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

int main() {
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

    if (failures) {
        std::fprintf(stderr, "%d C++ check(s) failed\n", failures);
        return 1;
    }
    std::printf("C++ tests: all checks passed\n");
    return 0;
}
