/* C tests of the reward plugin: build, pretrain, observe, update, score, checkpoint, and a
 * VecEnv that returns the learned reward beside the env's. Usage: test_reward TMPDIR */
#include <math.h>
#include <string.h>
#include "mpg.h"
#include "check.h"

/* Small networks keep the test quick; the defaults are the paper's. */
static const char *SMALL = "{\"hidden\": 32, \"lstm_hidden\": 16, \"demo_len\": 8, \"batch_size\": 32}";

int main(int argc, char **argv) {
    if (argc != 2) {
        fprintf(stderr, "usage: %s TMPDIR\n", argv[0]);
        return 2;
    }
    MpgDataset *target = NULL, *pool = NULL;
    CHECK_OK(mpg_dataset_generate("MPG-GridCorners-BottomLeft-v0", NULL, 2, 0, &target));
    CHECK_OK(mpg_dataset_generate("MPG-GridCorners-TopRight-v0", NULL, 4, 100, &pool));

    MpgReward *r = NULL;
    CHECK_STATUS(mpg_reward_new("telepathy", "MPG-GridCorners-BottomLeft-v0", SMALL, target, pool, 0, &r), MPG_STATUS_INVALID_ARGUMENT);
    CHECK(last_error_contains("telepathy"));
    CHECK_STATUS(mpg_reward_new("mpg", "MPG-GridCorners-BottomLeft-v0", "{\"hiden\": 3}", target, pool, 0, &r), MPG_STATUS_INVALID_OPTIONS);
    CHECK_STATUS(mpg_reward_new("mpg", "MPG-GridCorners-BottomLeft-v0", "[32]", target, pool, 0, &r), MPG_STATUS_INVALID_OPTIONS);
    CHECK(last_error_contains("object"));
    CHECK_STATUS(mpg_reward_new("mpg", "MPG-GridCorners-BottomLeft-v0", "{\"batch_size\": 0}", target, pool, 0, &r), MPG_STATUS_INVALID_OPTIONS);
    CHECK_STATUS(mpg_reward_new("mpg", "MPG-Nope-v0", SMALL, target, pool, 0, &r), MPG_STATUS_UNKNOWN_ID);
    CHECK_STATUS(mpg_reward_new("mpg", "MPG-GridCorners-BottomLeft-v0", SMALL, NULL, pool, 0, &r), MPG_STATUS_NULL_PARAMETER);
    CHECK(r == NULL);
    CHECK_OK(mpg_reward_new("mpg", "MPG-GridCorners-BottomLeft-v0", SMALL, target, pool, 0, &r));
    mpg_dataset_free(target); /* the model copied what it needs */
    mpg_dataset_free(pool);

    MpgRewardStats st;
    /* the step-count rule every door applies */
    CHECK_STATUS(mpg_reward_pretrain(r, 0, &st), MPG_STATUS_INVALID_ARGUMENT);
    CHECK(last_error_contains("1..=100000"));
    CHECK_STATUS(mpg_reward_pretrain(r, 100001, &st), MPG_STATUS_INVALID_ARGUMENT);
    CHECK_STATUS(mpg_reward_update(r, 0, &st), MPG_STATUS_INVALID_ARGUMENT);
    CHECK_OK(mpg_reward_pretrain(r, 5, &st));
    CHECK(st.disc_steps == 5 && isfinite(st.disc_loss));

    float obs[6] = {3, 3, 0, 2, 1, 2}, act[2] = {1, 2}, next[6] = {3, 2, 1, 1, 1, 2}, done[2] = {0, 0};
    CHECK_OK(mpg_reward_observe(r, obs, 6, act, 2, next, 6, done, 2));
    CHECK_OK(mpg_reward_update(r, 2, &st));
    CHECK(st.disc_steps == 2 && st.prox_steps == 2);
    /* separate counts: the proximity may train on more of a rollout than d does */
    CHECK_OK(mpg_reward_update_steps(r, 1, 3, &st));
    CHECK(st.disc_steps == 1 && st.prox_steps == 3 && isnan(st.disc_loss) == 0);
    CHECK_OK(mpg_reward_update_steps(r, 0, 2, NULL));
    CHECK_STATUS(mpg_reward_update_steps(r, 0, 0, &st), MPG_STATUS_INVALID_ARGUMENT);
    CHECK(last_error_contains("at least one"));
    CHECK_STATUS(mpg_reward_update_steps(r, 1, 100001, &st), MPG_STATUS_INVALID_ARGUMENT);
    CHECK_STATUS(mpg_reward_update_steps(NULL, 1, 1, &st), MPG_STATUS_NULL_PARAMETER);
    float rew[2], d[2], p[2], pn[2];
    CHECK_OK(mpg_reward_score(r, obs, 6, act, 2, next, 6, done, 2, rew, d, p, pn));
    for (int i = 0; i < 2; i++) {
        CHECK(isfinite(rew[i]) && d[i] >= 0.0f && d[i] <= 1.0f);
    }
    /* wrong lengths and NaN inputs */
    CHECK_STATUS(mpg_reward_score(r, obs, 5, act, 2, next, 6, done, 2, rew, NULL, NULL, NULL), MPG_STATUS_SHAPE);
    /* a row count whose product overflows is a shape error, not a panic */
    const size_t huge = ((size_t)1 << 63) + 1;
    CHECK_STATUS(mpg_reward_score(r, obs, 6, act, 2, next, 6, done, huge, rew, NULL, NULL, NULL), MPG_STATUS_SHAPE);
    CHECK_STATUS(mpg_reward_observe(r, obs, 6, act, 2, next, 6, done, huge), MPG_STATUS_SHAPE);
    CHECK_STATUS(mpg_reward_observe(r, obs, huge, act, 2, next, 6, done, 2), MPG_STATUS_SHAPE);
    float bad[6] = {3, NAN, 0, 2, 1, 2};
    CHECK_STATUS(mpg_reward_score(r, bad, 6, act, 2, next, 6, done, 2, rew, NULL, NULL, NULL), MPG_STATUS_INVALID_ARGUMENT);
    CHECK_STATUS(mpg_reward_observe(r, bad, 6, act, 2, next, 6, done, 2), MPG_STATUS_INVALID_ARGUMENT);

    /* checkpoint round trip gives the same scores */
    char dir[512];
    snprintf(dir, sizeof dir, "%s/reward_ckpt", argv[1]);
    CHECK_OK(mpg_reward_save(r, dir));
    MpgReward *back = NULL;
    CHECK_OK(mpg_reward_load(dir, &back));
    float rew2[2];
    CHECK_OK(mpg_reward_score(back, obs, 6, act, 2, next, 6, done, 2, rew2, NULL, NULL, NULL));
    CHECK(memcmp(rew, rew2, sizeof rew) == 0);
    MpgReward *none = NULL;
    CHECK_STATUS(mpg_reward_load("/nonexistent/mpg/ckpt", &none), MPG_STATUS_IO);
    CHECK(none == NULL);

    /* a VecEnv with the learned reward beside the env's */
    enum { N = 4 };
    MpgVecEnv *v = NULL;
    CHECK_OK(mpg_vec_env_new("MPG-GridCorners-BottomLeft-v0", NULL, N, NULL, &v));
    float learned[N], vobs[N * 3], acts[N] = {0, 1, 2, 3}, envr[N];
    bool te[N], tr[N], su[N];
    CHECK_STATUS(mpg_vec_env_learned_rewards(v, learned, N), MPG_STATUS_INVALID_STATE);
    CHECK_OK(mpg_vec_env_set_reward(v, back));
    mpg_reward_free(back); /* the VecEnv holds its own reference */
    CHECK_OK(mpg_vec_env_reset(v, 0, vobs, N * 3));
    for (int t = 0; t < 60; t++) {
        CHECK_OK(mpg_vec_env_step(v, acts, N, vobs, N * 3, envr, te, tr, su, N));
        CHECK_OK(mpg_vec_env_learned_rewards(v, learned, N));
        for (int i = 0; i < N; i++) CHECK(isfinite(learned[i]));
    }
    MpgVecEnv *maze = NULL;
    CHECK_OK(mpg_vec_env_new("MPG-Maze2D-v0", NULL, 2, NULL, &maze));
    CHECK_STATUS(mpg_vec_env_set_reward(maze, r), MPG_STATUS_SHAPE);
    mpg_vec_env_free(maze);
    mpg_vec_env_free(v);
    mpg_reward_free(r);
    if (g_failures) {
        fprintf(stderr, "%d reward check(s) failed\n", g_failures);
        return 1;
    }
    printf("C reward tests: all checks passed\n");
    return 0;
}
