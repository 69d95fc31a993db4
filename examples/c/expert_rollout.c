/* Roll out the scripted expert on the Maze2D target task and report success. */
#include <stdio.h>
#include "mpg.h"

int main(void) {
    MpgEnv *env = NULL;
    MpgPolicy *expert = NULL;
    if (mpg_env_new("MPG-Maze2D-v0", "{\"terminate_on_success\": true}", &env) != MPG_STATUS_OK ||
        mpg_policy_new(env, false, &expert) != MPG_STATUS_OK) {
        char msg[MPG_ERROR_MESSAGE_MAX];
        mpg_last_error_message(msg, sizeof msg, NULL);
        fprintf(stderr, "mpg: %s\n", msg);
        mpg_env_free(env);
        return 1;
    }
    float obs[12], action[2];
    MpgStepInfo info = {0};
    int t = 0;
    mpg_env_reset(env, 7, obs, 12);
    mpg_policy_reset(expert, 7);
    while (!info.terminated && !info.truncated) {
        mpg_policy_act(expert, obs, 12, action, 2);
        mpg_env_step(env, action, 2, obs, 12, &info);
        t++;
    }
    printf("success=%d after %d steps, final position (%.2f, %.2f)\n", info.success, t, obs[0], obs[1]);
    mpg_policy_free(expert);
    mpg_env_free(env);
    return info.success ? 0 : 1;
}
