/* A stream of frames through the C ABI, in C99, written from the header alone: a ring of RING
 * frames (SNF_SCENE_RING) in fixed memory takes every frame of the clip as it arrives, the
 * oldest dropped; each new frame is dehazed at once (before any refit) and then the fit goes on
 * for a short step budget from where it stopped. Checked: every frame dehazed closer to its
 * clear frame than its input; no device buffer allocated and no Vulkan object created after
 * snf_scene_create(), by the first fit and dehaze or any frame after (the counters); the first loss of each
 * continued fit close to the loss before (warm start); and, in the deterministic mode, two
 * scenes fitted with the same seed render the same bytes. Run by ffi/tests/c_abi.rs.
 *
 * usage: stream_test SCENE_FILE RING STEPS_PER_FRAME */
#include "scatternerf.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "test_support.h"

static snf_scene_config config_of(const test_scene *s, uint32_t ring, uint32_t flags) {
    snf_scene_config c;
    memset(&c, 0, sizeof c);
    c.struct_size = sizeof c;
    c.max_frames = ring;
    c.max_width = s->width;
    c.max_height = s->height;
    c.rays_per_step = 256;
    c.samples_per_ray = 24;
    c.grid_levels = 8;
    c.grid_log2_table = 14;
    c.mlp_width = 16;
    c.lr_decay_steps = 400;
    c.seed = 7;
    c.flags = flags;
    return c;
}

/* The frame's dehazed output (index in the ring), RGB8. */
static void dehaze(snf_scene *scene, int32_t index, uint8_t *out, uint32_t w, uint32_t h) {
    snf_render_request r;
    snf_render_output o;
    memset(&r, 0, sizeof r);
    r.struct_size = sizeof r;
    r.frame = index;
    r.fog_scale = 1.0f;
    memset(&o, 0, sizeof o);
    o.struct_size = sizeof o;
    o.dehazed.format = SNF_FORMAT_RGB8;
    o.dehazed.width = w;
    o.dehazed.height = h;
    o.dehazed.data = out;
    REQUIRE_OK(snf_scene_render(scene, &r, &o));
}

typedef struct losses {
    double v[64];
    uint32_t n;
} losses;

static int keep_loss(const snf_progress *p, void *user) {
    losses *l = (losses *)user;
    if (l->n < 64) l->v[l->n++] = p->loss;
    return 0;
}

static void fit(snf_scene *scene, uint32_t steps, losses *l, snf_fit_result *result) {
    snf_fit_options o;
    memset(&o, 0, sizeof o);
    o.struct_size = sizeof o;
    o.steps = steps;
    o.progress = keep_loss;
    o.user_data = l;
    memset(result, 0, sizeof *result);
    result->struct_size = sizeof *result;
    REQUIRE_OK(snf_scene_fit(scene, &o, result));
}

static int cmp_double(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static double median(double *v, uint32_t n) {
    qsort(v, n, sizeof *v, cmp_double);
    return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

static snf_counters counters(void) {
    snf_counters c;
    memset(&c, 0, sizeof c);
    c.struct_size = sizeof c;
    REQUIRE_OK(snf_counters_get(&c));
    return c;
}

static void stream(snf_engine *engine, const test_scene *s, uint32_t ring, uint32_t steps) {
    snf_scene_config cfg = config_of(s, ring, SNF_SCENE_RING);
    snf_scene *scene = NULL;
    snf_counters created, set_up, end;
    snf_fit_result result;
    losses first_fit;
    size_t n = (size_t)s->width * s->height * 3;
    uint8_t *out = (uint8_t *)malloc(n);
    double *warm = (double *)malloc(sizeof(double) * s->frames);
    double settled, worst_margin = 1e9, sum_dehazed = 0.0, sum_input = 0.0;
    uint32_t i, count = 0, warm_n = 0, streamed = 0;

    REQUIRE_OK(snf_scene_create(engine, &cfg, NULL, &scene));
    created = counters();
    for (i = 0; i < ring; ++i) {
        snf_frame f = frame_of(s, i);
        REQUIRE_OK(snf_scene_add_frame(scene, &f));
    }
    memset(&first_fit, 0, sizeof first_fit);
    fit(scene, 150, &first_fit, &result);
    dehaze(scene, (int32_t)ring - 1, out, s->width, s->height);
    set_up = counters();
    settled = median(first_fit.v + first_fit.n - 6, 6);
    for (i = ring; i < s->frames; ++i) {
        snf_frame f = frame_of(s, i);
        losses l;
        double d, in;
        REQUIRE_OK(snf_scene_add_frame(scene, &f));
        REQUIRE_OK(snf_scene_frame_count(scene, &count));
        CHECK(count == ring, "frame count %u after %u frames, ring %u", count, i + 1, ring);
        /* The newest frame is the last index; dehazed before any refit. */
        dehaze(scene, (int32_t)ring - 1, out, s->width, s->height);
        d = psnr_rgb8(out, s->frame[i].clear, n);
        in = psnr_rgb8(s->frame[i].foggy, s->frame[i].clear, n);
        CHECK(d > in, "frame %u: dehazed %.2f dB, input %.2f dB", i, d, in);
        if (d - in < worst_margin) worst_margin = d - in;
        sum_dehazed += d;
        sum_input += in;
        memset(&l, 0, sizeof l);
        fit(scene, steps, &l, &result);
        CHECK(result.steps == 150 + (i - ring + 1) * steps, "frame %u: %u steps in all", i, result.steps);
        if (l.n > 0) warm[warm_n++] = l.v[0];
        ++streamed;
    }
    end = counters();
    printf("streamed %u frames through a ring of %u (%u x %u): dehazed %.2f dB vs input %.2f dB on average, "
           "worst margin %.2f dB\n",
           streamed, ring, s->width, s->height, sum_dehazed / streamed, sum_input / streamed, worst_margin);
    CHECK(end.device_buffers == created.device_buffers, "device buffers %llu after creation, %llu at the end",
          (unsigned long long)created.device_buffers, (unsigned long long)end.device_buffers);
    CHECK(set_up.vulkan_objects == created.vulkan_objects,
          "Vulkan objects %llu after creation, %llu after the first fit and dehaze",
          (unsigned long long)created.vulkan_objects, (unsigned long long)set_up.vulkan_objects);
    CHECK(end.vulkan_objects == created.vulkan_objects, "Vulkan objects %llu after creation, %llu at the end",
          (unsigned long long)created.vulkan_objects, (unsigned long long)end.vulkan_objects);
    printf("counters: device buffers %llu (creation) -> %llu; Vulkan objects %llu (creation) -> %llu (first fit "
           "and dehaze) -> %llu\n",
           (unsigned long long)created.device_buffers, (unsigned long long)end.device_buffers,
           (unsigned long long)created.vulkan_objects, (unsigned long long)set_up.vulkan_objects,
           (unsigned long long)end.vulkan_objects);
    /* Warm start: one batch's loss is noisy, so medians: the first loss of each continued fit
     * against the last losses of the first fit, and far below the cold start's. */
    {
        double w = median(warm, warm_n);
        printf("first loss of a continued fit: median %.4f; before: %.4f; cold start %.4f\n", w, settled,
               first_fit.v[0]);
        CHECK(w < 2.0 * settled && w < 0.2 * first_fit.v[0], "warm %.4f, settled %.4f, cold %.4f", w, settled,
              first_fit.v[0]);
    }
    snf_scene_destroy(scene);
    free(out);
    free(warm);
}

static void deterministic(snf_engine *engine, const test_scene *s) {
    uint8_t *a, *b;
    size_t n = (size_t)s->width * s->height * 3;
    int run;
    a = (uint8_t *)malloc(n);
    b = (uint8_t *)malloc(n);
    for (run = 0; run < 2; ++run) {
        snf_scene_config cfg = config_of(s, 6, SNF_SCENE_DETERMINISTIC);
        snf_scene *scene = NULL;
        snf_fit_result result;
        losses l;
        uint32_t i;
        REQUIRE_OK(snf_scene_create(engine, &cfg, NULL, &scene));
        for (i = 0; i < 6; ++i) {
            snf_frame f = frame_of(s, i);
            REQUIRE_OK(snf_scene_add_frame(scene, &f));
        }
        memset(&l, 0, sizeof l);
        fit(scene, 30, &l, &result);
        dehaze(scene, 3, run ? b : a, s->width, s->height);
        snf_scene_destroy(scene);
    }
    CHECK(memcmp(a, b, n) == 0, "two deterministic fits with one seed rendered different bytes");
    printf("deterministic: two fits with one seed gave %s bytes\n", memcmp(a, b, n) == 0 ? "identical" : "different");
    free(a);
    free(b);
}

int main(int argc, char **argv) {
    test_scene s;
    snf_engine_config ec;
    snf_engine *engine = NULL;
    uint32_t ring, steps;
    if (argc != 4) {
        fprintf(stderr, "usage: %s SCENE_FILE RING STEPS_PER_FRAME\n", argv[0]);
        return 2;
    }
    if (!read_test_scene(argv[1], &s)) {
        fprintf(stderr, "cannot read %s\n", argv[1]);
        return 2;
    }
    ring = (uint32_t)atoi(argv[2]);
    steps = (uint32_t)atoi(argv[3]);
    memset(&ec, 0, sizeof ec);
    ec.struct_size = sizeof ec;
    ec.device_index = -1;
    REQUIRE_OK(snf_engine_create(&ec, &engine));
    stream(engine, &s, ring, steps);
    deterministic(engine, &s);
    snf_engine_destroy(engine);
    free_test_scene(&s);
    return checks_result("stream");
}
