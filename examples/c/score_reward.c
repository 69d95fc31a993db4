/* Train a small MPG reward on grid-world demos and score transitions with it, as a C RL loop
 * would: build from demos, pretrain, observe policy transitions, update, score. */
#include <stdio.h>
#include "mpg.h"

static int fail(const char *what) {
    char msg[MPG_ERROR_MESSAGE_MAX];
    mpg_last_error_message(msg, sizeof msg, NULL);
    fprintf(stderr, "%s: %s\n", what, msg);
    return 1;
}

int main(void) {
    MpgDataset *target = NULL, *pool = NULL;
    if (mpg_dataset_generate("MPG-GridCorners-BottomLeft-v0", NULL, 1, 0, &target) != MPG_STATUS_OK) return fail("target demos");
    if (mpg_dataset_generate("MPG-GridCorners-TopRight-v0", NULL, 20, 1000000, &pool) != MPG_STATUS_OK) return fail("pool demos");
    MpgReward *r = NULL;
    /* Small networks for a quick example; leave config_json NULL for the paper's sizes. */
    const char *cfg = "{\"hidden\": 64, \"lstm_hidden\": 32, \"demo_len\": 10, \"batch_size\": 64}";
    if (mpg_reward_new("mpg", "MPG-GridCorners-BottomLeft-v0", cfg, target, pool, 0, &r) != MPG_STATUS_OK) return fail("reward");
    mpg_dataset_free(target);
    mpg_dataset_free(pool);
    MpgRewardStats st;
    if (mpg_reward_pretrain(r, 20, &st) != MPG_STATUS_OK) return fail("pretrain");
    printf("pretrain: disc loss %.3f, accuracy %.2f\n", st.disc_loss, st.disc_accuracy);

    /* Two transitions: moving left towards the bottom-left corner, and moving right, away. */
    float obs[6] = {3, 1, 0, 3, 1, 0}, act[2] = {2, 3}, next[6] = {2, 1, 2, 4, 1, 3}, done[2] = {0, 0};
    if (mpg_reward_observe(r, obs, 6, act, 2, next, 6, done, 2) != MPG_STATUS_OK) return fail("observe");
    if (mpg_reward_update(r, 2, &st) != MPG_STATUS_OK) return fail("update");
    float rew[2], d[2], p[2], pn[2];
    if (mpg_reward_score(r, obs, 6, act, 2, next, 6, done, 2, rew, d, p, pn) != MPG_STATUS_OK) return fail("score");
    for (int i = 0; i < 2; i++)
        printf("transition %d: reward %.3f = d %.3f + lambda * (p %.4f - p' %.4f)\n", i, rew[i], d[i], p[i], pn[i]);
    mpg_reward_free(r);
    return 0;
}
