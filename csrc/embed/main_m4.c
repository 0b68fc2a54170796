/*
 * main_m4.c -- a minimal bare-metal Cortex-M4 image running an exported
 * int16 policy: the footprint probe of `make m4` (bench/bench_embedded.py).
 *
 * No OS, no heap, no printf: a vector table, a reset handler that sets up
 * .data/.bss, and a control loop that reads an observation from `obs_in`,
 * computes the action into `act_out` (both volatile, standing in for sensor
 * and actuator registers). The model is linked in as the const array that
 * `hdpg export --format c` writes (MODEL_C in the Makefile), so it lives in
 * flash; RAM holds the hdpg_model struct, the work buffer and the stack.
 * OBS_DIM / ACT_DIM size the static buffers (compile-time, as firmware does).
 */
#include <stdint.h>
#include "hdpg_model.h"
#include "m4_startup.h"


extern const uint64_t hdpg_model_data[];
extern const size_t hdpg_model_data_size;

volatile double obs_in[OBS_DIM];
volatile double act_out[ACT_DIM];
volatile int32_t hdpg_status_out;

static hdpg_model model;
static uint64_t work[HDPG_MODEL_WORK_WORDS_Q15(OBS_DIM, ACT_DIM)];   /* int16 only */

int main(void)
{
    hdpg_status st = hdpg_model_load(&model, hdpg_model_data, hdpg_model_data_size);
    hdpg_status_out = (int32_t)st;
    if (st != HDPG_OK || model.n != OBS_DIM || model.m != ACT_DIM)
        for (;;) {}
    for (;;) {                        /* the control loop */
        double obs[OBS_DIM], action[ACT_DIM];
        for (int k = 0; k < OBS_DIM; k++)
            obs[k] = obs_in[k];
        st = hdpg_model_act(action, NULL, work, sizeof work, &model, obs);
        hdpg_status_out = (int32_t)st;
        for (int j = 0; j < ACT_DIM; j++)
            act_out[j] = action[j];
    }
}

/* ---- startup (m4_startup.h), then main */
void Reset_Handler(void)
{
    hdpg_m4_startup();
    (void)main();
    for (;;) {}
}
