// A C++ learner's loop with the MPG reward: collect transitions with a VecEnv, score them
// with the learned reward, feed them to it and update it. A random policy stands in for the
// learner's own (this example is about the reward plugin, not the policy update).
//
// Build: g++ -std=c++17 reward_loop.cpp $(pkg-config --cflags --libs mpg) -o reward_loop
#include <cstdio>
#include <random>
#include <vector>

#include "mpg.hpp"

int main() try {
    const char *id = "MPG-GridCorners-BottomLeft-v0";
    // The target task's few demos, and the other tasks' demos as the multi-task pool.
    auto target = mpg::Dataset::generate(id, 2, 0);
    auto pool = mpg::Dataset::generate("MPG-GridCorners-TopRight-v0", 4, 100);
    // Small networks keep the example quick; "" gives the paper's defaults.
    mpg::Reward reward("mpg", id, target, &pool, 0,
                       R"({"hidden": 32, "lstm_hidden": 16, "demo_len": 8, "batch_size": 32})");
    MpgRewardStats st = reward.pretrain(20);
    std::printf("pretrain: %zu discriminator steps, loss %.3f\n", st.disc_steps, st.disc_loss);

    const size_t num_actions = mpg::Env(id).dims().num_actions;
    mpg::VecEnv envs(id, 4);  // NEXT_STEP autoreset: the step after an episode's end resets it
    envs.set_reward(reward);  // every step is also scored with the learned reward
    const size_t n = envs.size(), od = envs.obs_dim();
    std::mt19937 rng(7);
    std::uniform_int_distribution<size_t> pick(0, num_actions - 1);
    envs.reset(0);
    for (int iteration = 0; iteration < 3; ++iteration) {
        std::vector<float> obs, acts, next, dones;
        double learned = 0.0;
        for (int t = 0; t < 16; ++t) {
            std::vector<float> prev = envs.obs, a(n);
            for (auto &x : a) x = static_cast<float>(pick(rng));
            envs.step(a);
            auto fin = envs.final_obs();
            auto r = envs.learned_rewards();
            for (size_t i = 0; i < n; ++i) {
                if (fin.was_reset[i]) continue;  // a reset step is no transition
                obs.insert(obs.end(), prev.begin() + i * od, prev.begin() + (i + 1) * od);
                acts.push_back(a[i]);
                next.insert(next.end(), envs.obs.begin() + i * od, envs.obs.begin() + (i + 1) * od);
                dones.push_back(envs.terminated[i] ? 1.0f : 0.0f);
                learned += r[i];
            }
        }
        reward.observe(obs, acts, next, dones);
        st = reward.update(5);
        // After the update the same batch scores differently: the VecEnv sees it too.
        auto s = reward.score(obs, acts, next, dones);
        double after = 0.0;
        for (float x : s.rewards) after += x;
        std::printf("iteration %d: %zu transitions, mean learned reward %.3f (%.3f after update), "
                    "discriminator accuracy %.2f\n",
                    iteration, dones.size(), learned / dones.size(), after / dones.size(), st.disc_accuracy);
    }
    return 0;
} catch (const mpg::Error &e) {
    std::fprintf(stderr, "mpg: %s (%s)\n", e.what(), mpg_status_str(e.status()));
    return 1;
}
