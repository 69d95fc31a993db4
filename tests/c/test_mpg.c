#define _POSIX_C_SOURCE 200809L
/* C tests of libmpg: environments, batched stepping, datasets and every documented error path.
 * Usage: test_mpg TMPDIR PARITY_OUT
 *   TMPDIR      a scratch directory for dataset files
 *   PARITY_OUT  file that receives the expert rollout of MPG-Maze2D-v0, seed 3, 200 steps, in
 *               the bit format of `mpg rollout` (compared with the CLI by run.sh)
 */
#include <math.h>
#include <stdint.h>
#include <string.h>
#include <unistd.h>
#include "mpg.h"
#include "mpg.h" /* included twice on purpose: the include guard must hold */
#include "check.h"

static void write_bits(FILE *f, const float *obs, size_t n) {
    for (size_t i = 0; i < n; i++) {
        uint32_t b;
        memcpy(&b, &obs[i], sizeof b);
        fprintf(f, "%s%08x", i ? " " : "", (unsigned)b);
    }
    fputc('\n', f);
}

static void test_versions(void) {
    CHECK((mpg_abi_version() >> 16) == MPG_ABI_VERSION_MAJOR);
    CHECK((mpg_abi_version() & 0xffff) == MPG_ABI_VERSION_MINOR);
    CHECK(strlen(mpg_version()) > 0);
    CHECK(strcmp(mpg_status_str(MPG_STATUS_OK), "ok") == 0);
    CHECK(strcmp(mpg_status_str(123456u), "unknown status") == 0);
}

static void test_registry(void) {
    size_t n = mpg_registry_len();
    /* 5 maze + 4 grid + 7 FactorWorld targets + 18 FactorWorld pool tasks */
    CHECK(n >= 34);
    const char *want[] = {"MPG-Maze2D-v0", "MPG-GridCorners-BottomLeft-v0", "MPG-DoorLock-v0", "MPG-Hammer-v0", "MPG-PickPlace-v0"};
    int found[5] = {0};
    for (size_t i = 0; i < n; i++) {
        char id[128];
        size_t len = 0;
        CHECK_OK(mpg_registry_id(i, id, sizeof id, &len));
        CHECK(len == strlen(id));
        for (int k = 0; k < 5; k++)
            if (strcmp(id, want[k]) == 0) found[k] = 1;
        /* every registered id can be made and stepped from C */
        MpgEnv *e = NULL;
        CHECK_OK(mpg_env_new(id, NULL, &e));
        MpgEnvDims dims;
        CHECK_OK(mpg_env_dims(e, &dims));
        float o[64], a[8] = {0};
        MpgStepInfo si;
        CHECK(dims.obs_dim <= 64 && dims.act_dim <= 8);
        if (dims.obs_dim <= 64 && dims.act_dim <= 8) {
            CHECK_OK(mpg_env_reset(e, 1, o, dims.obs_dim));
            CHECK_OK(mpg_env_step(e, a, dims.act_dim, o, dims.obs_dim, &si));
        }
        mpg_env_free(e);
    }
    for (int k = 0; k < 5; k++) CHECK(found[k]);
    char tiny[4];
    size_t need = 0;
    CHECK_STATUS(mpg_registry_id(0, tiny, sizeof tiny, &need), MPG_STATUS_BUFFER_TOO_SMALL);
    CHECK(need > sizeof tiny);
    CHECK_STATUS(mpg_registry_id(n, tiny, sizeof tiny, NULL), MPG_STATUS_INVALID_ARGUMENT);
    char spec[4096];
    CHECK_OK(mpg_registry_spec_json("MPG-GridCorners-BottomLeft-v0", NULL, spec, sizeof spec, NULL));
    CHECK(strstr(spec, "\"Discrete\"") || strstr(spec, "\"discrete\""));
}

static void test_parity_rollout(const char *path) {
    MpgEnv *env = NULL;
    MpgPolicy *pol = NULL;
    CHECK_OK(mpg_env_new("MPG-Maze2D-v0", NULL, &env));
    MpgEnvDims d;
    CHECK_OK(mpg_env_dims(env, &d));
    CHECK(d.obs_dim == 12 && d.act_dim == 2 && d.num_actions == 0 && d.horizon == 1500);
    CHECK_OK(mpg_policy_new(env, false, &pol));
    float obs[12], act[2];
    MpgStepInfo info;
    FILE *f = fopen(path, "w");
    CHECK(f != NULL);
    if (!f) return;
    CHECK_OK(mpg_env_reset(env, 3, obs, 12));
    CHECK_OK(mpg_policy_reset(pol, 3));
    write_bits(f, obs, 12);
    for (int t = 0; t < 200; t++) {
        CHECK_OK(mpg_policy_act(pol, obs, 12, act, 2));
        CHECK_OK(mpg_env_step(env, act, 2, obs, 12, &info));
        write_bits(f, obs, 12);
        if (info.terminated || info.truncated) break;
    }
    fclose(f);
    mpg_policy_free(pol);
    mpg_env_free(env);
}

static void test_expert_solves_grid(void) {
    MpgEnv *env = NULL;
    MpgPolicy *pol = NULL;
    CHECK_OK(mpg_env_new("MPG-GridCorners-BottomLeft-v0", "{\"terminate_on_success\": true}", &env));
    CHECK_OK(mpg_policy_new(env, false, &pol));
    float obs[3], act[1];
    MpgStepInfo info = {0};
    CHECK_OK(mpg_env_reset(env, 11, obs, 3));
    for (int t = 0; t < 50; t++) {
        CHECK_OK(mpg_policy_act(pol, obs, 3, act, 1));
        CHECK_OK(mpg_env_step(env, act, 1, obs, 3, &info));
        if (info.terminated || info.truncated) break;
    }
    CHECK(info.terminated && info.success);
    mpg_policy_free(pol);
    mpg_env_free(env);
}

static void test_error_paths(void) {
    MpgEnv *env = NULL;
    float obs[12], small[4], act[2] = {0.1f, 0.2f};
    MpgStepInfo info;
    /* unknown id, malformed JSON, unknown option field */
    CHECK_STATUS(mpg_env_new("MPG-Nope-v0", NULL, &env), MPG_STATUS_UNKNOWN_ID);
    CHECK(last_error_contains("MPG-Nope-v0"));
    CHECK(env == NULL); /* outputs untouched on failure */
    CHECK_STATUS(mpg_env_new("MPG-Maze2D-v0", "{not json", &env), MPG_STATUS_INVALID_OPTIONS);
    CHECK_STATUS(mpg_env_new("MPG-Maze2D-v0", "{\"horizn\": 3}", &env), MPG_STATUS_INVALID_OPTIONS);
    CHECK(last_error_contains("horizn"));
    /* options are a JSON object: an array does not fill the fields in order */
    CHECK_STATUS(mpg_env_new("MPG-Maze2D-v0", "[3]", &env), MPG_STATUS_INVALID_OPTIONS);
    CHECK(last_error_contains("object"));
    CHECK(env == NULL);
    /* NULL arguments */
    CHECK_STATUS(mpg_env_new(NULL, NULL, &env), MPG_STATUS_NULL_PARAMETER);
    CHECK_STATUS(mpg_env_new("MPG-Maze2D-v0", NULL, NULL), MPG_STATUS_NULL_PARAMETER);
    CHECK_STATUS(mpg_env_reset(NULL, 0, obs, 12), MPG_STATUS_NULL_PARAMETER);
    CHECK_STATUS(mpg_env_step(NULL, act, 2, obs, 12, &info), MPG_STATUS_NULL_PARAMETER);
    mpg_env_free(NULL);
    mpg_policy_free(NULL);
    mpg_vec_env_free(NULL);
    mpg_dataset_free(NULL);

    CHECK_OK(mpg_env_new("MPG-Maze2D-v0", "{\"horizon\": 3}", &env));
    /* step before reset */
    CHECK_STATUS(mpg_env_step(env, act, 2, obs, 12, &info), MPG_STATUS_INVALID_STATE);
    /* too-small buffer and wrong lengths */
    CHECK_STATUS(mpg_env_reset(env, 0, small, 4), MPG_STATUS_SHAPE);
    CHECK_OK(mpg_env_reset(env, 0, obs, 12));
    CHECK_STATUS(mpg_env_step(env, act, 1, obs, 12, &info), MPG_STATUS_SHAPE);
    CHECK_STATUS(mpg_env_step(env, act, 2, small, 4, &info), MPG_STATUS_SHAPE);
    CHECK_STATUS(mpg_env_step(env, NULL, 2, obs, 12, &info), MPG_STATUS_NULL_PARAMETER);
    CHECK_STATUS(mpg_env_step(env, act, 2, obs, 12, NULL), MPG_STATUS_NULL_PARAMETER);
    /* NaN action: rejected, and the observation buffer is left as it was */
    float before[12];
    memcpy(before, obs, sizeof obs);
    float nan_act[2] = {NAN, 0.0f};
    CHECK_STATUS(mpg_env_step(env, nan_act, 2, obs, 12, &info), MPG_STATUS_INVALID_ARGUMENT);
    CHECK(last_error_contains("finite"));
    CHECK(memcmp(before, obs, sizeof obs) == 0);
    /* use after the horizon */
    for (int t = 0; t < 3; t++) CHECK_OK(mpg_env_step(env, act, 2, obs, 12, &info));
    CHECK(info.truncated && !info.terminated);
    CHECK_STATUS(mpg_env_step(env, act, 2, obs, 12, &info), MPG_STATUS_INVALID_STATE);
    CHECK(last_error_contains("reset"));
    CHECK_OK(mpg_env_reset_unseeded(env, obs, 12));
    CHECK_OK(mpg_env_step(env, act, 2, obs, 12, &info));
    /* info values and keys */
    float dist[1];
    char key[32];
    CHECK_OK(mpg_env_info(env, dist, 1));
    CHECK(dist[0] > 0.0f);
    CHECK_OK(mpg_env_info_key(env, 0, key, sizeof key, NULL));
    CHECK(strcmp(key, "distance") == 0);
    CHECK_STATUS(mpg_env_info(env, dist, 2), MPG_STATUS_SHAPE);
    /* rendering: too small and right-sized buffers */
    static unsigned char rgb[32 * 32 * 3];
    CHECK_STATUS(mpg_env_render_rgb(env, 32, 32, rgb, 10), MPG_STATUS_BUFFER_TOO_SMALL);
    CHECK_OK(mpg_env_render_rgb(env, 32, 32, rgb, sizeof rgb));
    /* the last error survives a successful query of it, and is per-thread text */
    char msg[8];
    size_t need = 0;
    CHECK_STATUS(mpg_env_new("MPG-Nope-v0", NULL, &env), MPG_STATUS_UNKNOWN_ID);
    CHECK_STATUS(mpg_last_error_message(msg, sizeof msg, &need), MPG_STATUS_BUFFER_TOO_SMALL);
    CHECK(need > sizeof msg);
    /* a short buffer still gets the message's beginning, NUL-terminated (as snprintf) */
    CHECK(strlen(msg) == sizeof msg - 1);
    char whole[MPG_ERROR_MESSAGE_MAX];
    CHECK_OK(mpg_last_error_message(whole, sizeof whole, &need));
    CHECK(strlen(whole) == need && strncmp(whole, msg, sizeof msg - 1) == 0);
    /* a message past the maximum is cut to fit MPG_ERROR_MESSAGE_MAX */
    static char long_id[4000];
    memset(long_id, 'x', sizeof long_id - 1);
    CHECK_STATUS(mpg_env_new(long_id, NULL, &env), MPG_STATUS_UNKNOWN_ID);
    CHECK_OK(mpg_last_error_message(whole, sizeof whole, &need));
    CHECK(need == MPG_ERROR_MESSAGE_MAX - 1 && strlen(whole) == need);
    mpg_env_free(env);
}

static void test_vec_env(void) {
    enum { N = 8 };
    MpgVecEnv *v = NULL;
    MpgVecEnvConfig cfg = mpg_vec_env_config_default();
    cfg.autoreset = MPG_AUTORESET_SAME_STEP;
    cfg.num_threads = 2;
    CHECK_OK(mpg_vec_env_new("MPG-Maze2D-Blue-v0", "{\"horizon\": 5}", N, &cfg, &v));
    size_t n = 0, od = 0, ad = 0;
    CHECK_OK(mpg_vec_env_dims(v, &n, &od, &ad));
    CHECK(n == N && od == 12 && ad == 2);
    float obs[N * 12], acts[N * 2], rew[N], fin[N * 12];
    bool term[N], trunc[N], succ[N], has_final[N], was_reset[N];
    CHECK_OK(mpg_vec_env_reset(v, 42, obs, N * 12));
    /* env i is seeded with 42 + i: row 3 equals a single env reset with seed 45 */
    MpgEnv *single = NULL;
    float one[12];
    CHECK_OK(mpg_env_new("MPG-Maze2D-Blue-v0", "{\"horizon\": 5}", &single));
    CHECK_OK(mpg_env_reset(single, 45, one, 12));
    CHECK(memcmp(one, &obs[3 * 12], sizeof one) == 0);
    mpg_env_free(single);
    for (int i = 0; i < N * 2; i++) acts[i] = (i % 3) - 1.0f;
    for (int t = 0; t < 5; t++)
        CHECK_OK(mpg_vec_env_step(v, acts, N * 2, obs, N * 12, rew, term, trunc, succ, N));
    for (int i = 0; i < N; i++) CHECK(trunc[i]);
    CHECK_OK(mpg_vec_env_final_obs(v, fin, N * 12, has_final, was_reset, N));
    for (int i = 0; i < N; i++) CHECK(has_final[i]);
    /* wrong batch sizes and NaN anywhere in the batch */
    CHECK_STATUS(mpg_vec_env_step(v, acts, N * 2 - 1, obs, N * 12, rew, term, trunc, succ, N), MPG_STATUS_SHAPE);
    CHECK_STATUS(mpg_vec_env_step(v, acts, N * 2, obs, N * 12, rew, term, trunc, succ, N - 1), MPG_STATUS_SHAPE);
    acts[N * 2 - 1] = NAN;
    CHECK_STATUS(mpg_vec_env_step(v, acts, N * 2, obs, N * 12, rew, term, trunc, succ, N), MPG_STATUS_INVALID_ARGUMENT);
    CHECK(last_error_contains("env 7"));
    /* a config with a bad struct_size or autoreset value */
    MpgVecEnv *bad = NULL;
    MpgVecEnvConfig small_cfg = cfg;
    small_cfg.struct_size = 4;
    CHECK_STATUS(mpg_vec_env_new("MPG-Maze2D-v0", NULL, 2, &small_cfg, &bad), MPG_STATUS_INVALID_ARGUMENT);
    MpgVecEnvConfig bad_mode = cfg;
    bad_mode.autoreset = 99;
    CHECK_STATUS(mpg_vec_env_new("MPG-Maze2D-v0", NULL, 2, &bad_mode, &bad), MPG_STATUS_INVALID_ARGUMENT);
    CHECK_STATUS(mpg_vec_env_new("MPG-Maze2D-v0", NULL, 0, NULL, &bad), MPG_STATUS_INVALID_OPTIONS);
    /* the thread-count limit every door applies: refused, not clamped */
    MpgVecEnvConfig many = cfg;
    many.num_threads = 100000;
    CHECK_STATUS(mpg_vec_env_new("MPG-Maze2D-v0", NULL, 2, &many, &bad), MPG_STATUS_INVALID_OPTIONS);
    CHECK(last_error_contains("num_threads"));
    CHECK_STATUS(mpg_vec_env_new("MPG-Maze2D-v0", "[3]", 2, NULL, &bad), MPG_STATUS_INVALID_OPTIONS);
    CHECK(bad == NULL);
    /* a length no buffer can have is a shape error, not an overflow */
    CHECK_STATUS(mpg_vec_env_step(v, acts, ((size_t)1 << 63) + 1, obs, N * 12, rew, term, trunc, succ, N), MPG_STATUS_SHAPE);
    mpg_vec_env_free(v);
}

static void test_datasets(const char *dir) {
    MpgDataset *ds = NULL, *back = NULL;
    CHECK_OK(mpg_dataset_generate("MPG-GridCorners-TopRight-v0", NULL, 4, 7, &ds));
    MpgDatasetDims d;
    CHECK_OK(mpg_dataset_dims(ds, &d));
    CHECK(d.num_episodes == 4 && d.obs_dim == 3 && d.act_dim == 1);
    char stem[512];
    snprintf(stem, sizeof stem, "%s/grid_demo", dir);
    CHECK_OK(mpg_dataset_save(ds, stem));
    CHECK_OK(mpg_dataset_load(stem, &back));
    /* saving into a directory that does not exist names it and creates nothing */
    char missing[512], missing_stem[600];
    snprintf(missing, sizeof missing, "%s/no_such_dir", dir);
    snprintf(missing_stem, sizeof missing_stem, "%s/sub/demo", missing);
    CHECK_STATUS(mpg_dataset_save(ds, missing_stem), MPG_STATUS_IO);
    CHECK(last_error_contains("no_such_dir/sub"));
    FILE *gone = fopen(missing, "r");
    CHECK(gone == NULL);
    if (gone) fclose(gone);
    size_t len = 0;
    uint64_t seed = 0;
    CHECK_OK(mpg_dataset_episode_len(back, 1, &len, &seed));
    CHECK(len >= 1 && len <= 50 && seed == 8);
    float obs[50 * 3], acts[50], nobs[50 * 3];
    CHECK_OK(mpg_dataset_episode_read(back, 1, obs, sizeof obs / sizeof *obs, acts, 50, nobs, sizeof nobs / sizeof *nobs));
    CHECK_STATUS(mpg_dataset_episode_read(back, 1, obs, len * 3 - 1, acts, 50, NULL, 0), MPG_STATUS_BUFFER_TOO_SMALL);
    CHECK_STATUS(mpg_dataset_episode_len(back, 4, &len, NULL), MPG_STATUS_INVALID_ARGUMENT);
    /* a truncated file is a clear error naming it */
    char npz[600];
    snprintf(npz, sizeof npz, "%s.npz", stem);
    FILE *f = fopen(npz, "r+b");
    CHECK(f != NULL);
    if (f) {
        fseek(f, 0, SEEK_END);
        long size = ftell(f);
        fclose(f);
        CHECK(truncate(npz, size / 2) == 0);
    }
    MpgDataset *broken = NULL;
    CHECK_STATUS(mpg_dataset_load(stem, &broken), MPG_STATUS_FORMAT);
    CHECK(last_error_contains("grid_demo.npz"));
    CHECK(broken == NULL);
    CHECK_STATUS(mpg_dataset_generate("MPG-Nope-v0", NULL, 1, 0, &broken), MPG_STATUS_UNKNOWN_ID);
    mpg_dataset_free(back);
    mpg_dataset_free(ds);
}

int main(int argc, char **argv) {
    if (argc != 3) {
        fprintf(stderr, "usage: %s TMPDIR PARITY_OUT\n", argv[0]);
        return 2;
    }
    test_versions();
    test_registry();
    test_parity_rollout(argv[2]);
    test_expert_solves_grid();
    test_error_paths();
    test_vec_env();
    test_datasets(argv[1]);
    if (g_failures) {
        fprintf(stderr, "%d C check(s) failed\n", g_failures);
        return 1;
    }
    printf("C tests: all checks passed\n");
    return 0;
}
