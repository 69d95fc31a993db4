/* Step 64 grid-world envs together with random actions; count the successes. */
#include <stdio.h>
#include <stdlib.h>
#include "mpg.h"

enum { N = 64, STEPS = 200 };

int main(void) {
    MpgVecEnv *v = NULL;
    MpgVecEnvConfig cfg = mpg_vec_env_config_default();
    if (mpg_vec_env_new("MPG-GridCorners-BottomLeft-v0", NULL, N, &cfg, &v) != MPG_STATUS_OK) {
        char msg[MPG_ERROR_MESSAGE_MAX];
        mpg_last_error_message(msg, sizeof msg, NULL);
        fprintf(stderr, "mpg: %s\n", msg);
        return 1;
    }
    static float obs[N * 3], actions[N], rewards[N];
    static bool term[N], trunc[N], success[N];
    long successes = 0;
    mpg_vec_env_reset(v, 0, obs, N * 3);
    srand(0);
    for (int t = 0; t < STEPS; t++) {
        for (int i = 0; i < N; i++) actions[i] = (float)(rand() % 4);
        if (mpg_vec_env_step(v, actions, N, obs, N * 3, rewards, term, trunc, success, N) != MPG_STATUS_OK) break;
        for (int i = 0; i < N; i++) successes += success[i];
    }
    printf("%ld successful env-steps out of %d\n", successes, N * STEPS);
    mpg_vec_env_free(v);
    return 0;
}
