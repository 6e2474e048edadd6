/* Camera-resolution frames through the C ABI, in C99: frames added at their own size are fitted
 * at an integer downscale, and every output comes back at the size sent. Run by
 * ffi/tests/c_abi.rs on a generated clip whose size is a multiple of the factor.
 *
 * usage: resolution_test SCENE_FILE FACTOR STEPS   (FACTOR 0: the default downscale)
 * Checks: the default downscale of a 30-frame 1920x1080 capacity (1/8, within 512 MiB); config
 * errors; frames at the input size are taken, larger ones refused; outputs at the input size,
 * finite, every pixel written; held-out dehazed frames closer to the clear frames than the
 * foggy input; depth close to the measured depth at the input size (median relative error).
 * The last line, "result: ...", lets the driver compare factors. */
#define _POSIX_C_SOURCE 199309L /* clock_gettime under -std=c99 */
#include "scatternerf.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "test_support.h"

static double now_s(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static snf_scene_config config_of(uint32_t frames, uint32_t w, uint32_t h, uint32_t downscale) {
    snf_scene_config c;
    memset(&c, 0, sizeof c);
    c.struct_size = sizeof c;
    c.max_frames = frames;
    c.max_width = w;
    c.max_height = h;
    c.downscale = downscale;
    return c;
}

static int by_value(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static uint64_t item_bytes(const snf_footprint *fp, const char *name) {
    uint32_t i;
    for (i = 0; i < fp->item_count; ++i)
        if (strcmp(fp->items[i].name, name) == 0) return fp->items[i].bytes;
    return 0;
}

/* The default downscale of a capacity, read from its footprint (frame storage is 4 bytes a
 * fitted pixel in data.pixels), and the config errors. */
static void default_downscale(snf_engine *engine) {
    snf_footprint fp;
    snf_scene_config c = config_of(30, 1920, 1080, 0);
    snf_scene *scene = NULL;
    uint64_t want = 30ull * 240 * 135 * 4;
    memset(&fp, 0, sizeof fp);
    fp.struct_size = sizeof fp;
    c.memory_budget = 512ull << 20;
    REQUIRE_OK(snf_scene_plan(engine, &c, &fp));
    printf("30 x 1920x1080, default downscale: %.2f MiB of %.0f MiB, data.pixels %llu B\n",
           fp.total_bytes / 1048576.0, fp.budget_bytes / 1048576.0, (unsigned long long)item_bytes(&fp, "data.pixels"));
    CHECK(item_bytes(&fp, "data.pixels") == (want + 255) / 256 * 256, "fitted at 1/8 (240x135): %llu B of pixels",
          (unsigned long long)item_bytes(&fp, "data.pixels"));
    c = config_of(4, 64, 48, 0);
    REQUIRE_OK(snf_scene_plan(engine, &c, &fp));
    CHECK(item_bytes(&fp, "data.pixels") == 4ull * 64 * 48 * 4, "a small capacity is fitted as given");
    c = config_of(4, 64, 48, 49);
    EXPECT_STATUS(snf_scene_create(engine, &c, NULL, &scene), SNF_ERROR_INVALID_ARGUMENT);
    CHECK(scene == NULL && strstr(snf_last_error(), "downscale") != NULL, "message names the field: %s",
          snf_last_error());
    c = config_of(4, 64, 48, 2);
    c.reserved = 1;
    EXPECT_STATUS(snf_scene_plan(engine, &c, &fp), SNF_ERROR_INVALID_ARGUMENT);
}

int main(int argc, char **argv) {
    test_scene s;
    snf_engine *engine = NULL;
    snf_scene *scene = NULL;
    snf_engine_config ec;
    snf_scene_config sc;
    snf_footprint fp;
    snf_fit_options fo;
    uint32_t downscale, factor, steps, i, n_test = 0;
    size_t px, k;
    double psnr_dehazed = 0.0, psnr_input = 0.0, depth_err = 0.0, first_s = 0.0, later_s = 0.0;
    uint32_t rendered = 0;
    uint8_t *img;
    float *depth, *trans;
    double *rel;

    if (argc < 4 || !read_test_scene(argv[1], &s)) {
        fprintf(stderr, "usage: %s SCENE_FILE FACTOR STEPS\n", argv[0]);
        return 2;
    }
    downscale = (uint32_t)atoi(argv[2]);
    steps = (uint32_t)atoi(argv[3]);
    /* The default: the smallest factor that brings the capacity to SNF_MAX_FITTED_PIXELS. */
    for (factor = downscale ? downscale : 1;
         (uint64_t)s.frames * s.width * s.height / ((uint64_t)factor * factor) > SNF_MAX_FITTED_PIXELS; ++factor) {
    }
    px = (size_t)s.width * s.height;
    memset(&ec, 0, sizeof ec);
    ec.struct_size = sizeof ec;
    ec.device_index = -1;
    ec.flags = SNF_ENGINE_QUIET | (getenv("SNF_VALIDATION") ? SNF_ENGINE_VALIDATION : 0);
    REQUIRE_OK(snf_engine_create(&ec, &engine));
    default_downscale(engine);

    sc = config_of(s.frames, s.width, s.height, downscale);
    sc.memory_budget = 256u << 20;
    sc.rays_per_step = 256;
    sc.samples_per_ray = 32;
    sc.grid_levels = 8;
    sc.grid_log2_table = 14;
    sc.grid_max_resolution = 256;
    sc.seed = 1;
    memset(&fp, 0, sizeof fp);
    fp.struct_size = sizeof fp;
    REQUIRE_OK(snf_scene_create(engine, &sc, &fp, &scene));
    CHECK(item_bytes(&fp, "data.pixels") ==
              ((uint64_t)s.frames * (s.width / factor) * (s.height / factor) * 4 + 255) / 256 * 256,
          "frames stored at 1/%u: %llu B", factor, (unsigned long long)item_bytes(&fp, "data.pixels"));
    {
        /* Larger than the maximum (one fitted pixel more) is refused; the size sent is taken. */
        uint8_t *big = (uint8_t *)calloc((size_t)(s.width + factor) * s.height * 3, 1);
        snf_frame f = frame_of(&s, 0);
        f.camera.width = f.image.width = s.width + factor;
        f.image.data = big;
        f.depth.data = NULL;
        EXPECT_STATUS(snf_scene_add_frame(scene, &f), SNF_ERROR_INVALID_ARGUMENT);
        CHECK(strstr(snf_last_error(), "larger than") != NULL, "says why: %s", snf_last_error());
        free(big);
    }
    for (i = 0; i < s.frames; ++i) {
        snf_frame f = frame_of(&s, i);
        REQUIRE_OK(snf_scene_add_frame(scene, &f));
        n_test += s.frame[i].holdout;
    }
    memset(&fo, 0, sizeof fo);
    fo.struct_size = sizeof fo;
    fo.steps = steps;
    REQUIRE_OK(snf_scene_fit(scene, &fo, NULL));

    img = (uint8_t *)malloc(px * 3);
    depth = (float *)malloc(px * sizeof(float));
    trans = (float *)malloc(px * sizeof(float));
    rel = (double *)malloc(px * sizeof(double));
    for (i = 0; i < s.frames; ++i) {
        snf_render_request rq;
        snf_render_output ro;
        double t0;
        size_t n_depth = 0;
        int written = 1;
        if (!s.frame[i].holdout) continue;
        rq = request_frame((int32_t)i, 1.0f);
        ro = output_dehazed(img, s.width, s.height);
        ro.depth.format = SNF_FORMAT_F32;
        ro.depth.width = s.width;
        ro.depth.height = s.height;
        ro.depth.data = depth;
        ro.transmission = ro.depth;
        ro.transmission.data = trans;
        for (k = 0; k < px; ++k) depth[k] = trans[k] = NAN;
        t0 = now_s();
        REQUIRE_OK(snf_scene_render(scene, &rq, &ro));
        /* The first dehazed output renders every frame once for the fusion. */
        if (rendered++ == 0)
            first_s = now_s() - t0;
        else
            later_s += now_s() - t0;
        for (k = 0; k < px; ++k) {
            float z = s.frame[i].depth[k];
            written &= isfinite(depth[k]) && trans[k] >= 0.0f && trans[k] <= 1.0f;
            if (z > 0.0f && depth[k] > 0.0f) {
                rel[n_depth++] = fabs(depth[k] - z) / z;
            }
        }
        CHECK(written, "frame %u: every depth finite and transmission in [0, 1] at %ux%u", i, s.width, s.height);
        CHECK(n_depth > px / 2, "frame %u: depth at %zu of %zu pixels", i, n_depth, px);
        qsort(rel, n_depth, sizeof *rel, by_value);
        depth_err += (n_depth ? rel[n_depth / 2] : INFINITY) / n_test;
        psnr_dehazed += psnr_rgb8(img, s.frame[i].clear, px * 3) / n_test;
        psnr_input += psnr_rgb8(s.frame[i].foggy, s.frame[i].clear, px * 3) / n_test;
        if (factor > 1) {
            ro.dehazed.width = s.width / factor;
            ro.dehazed.height = s.height / factor;
            EXPECT_STATUS(snf_scene_render(scene, &rq, &ro), SNF_ERROR_INVALID_ARGUMENT); /* not the size sent */
        }
    }
    printf("fitted at 1/%u, outputs %ux%u: held-out dehazed %.2f dB vs clear (foggy input %.2f dB), depth median "
           "relative error %.3f; the first output %.2f s (every frame rendered for the fusion), then %.2f s a frame\n",
           factor, s.width, s.height, psnr_dehazed, psnr_input, depth_err, first_s,
           rendered > 1 ? later_s / (rendered - 1) : 0.0);
    CHECK(psnr_dehazed > psnr_input + 1.0, "dehazed %.2f vs input %.2f", psnr_dehazed, psnr_input);
    CHECK(depth_err < 0.15, "depth median relative error %.3f", depth_err);
    printf("result: dehazed_db %.4f depth_error %.5f\n", psnr_dehazed, depth_err);
    {
        /* Saved and loaded, the scene renders its frames at the size sent, its clear scene as
         * before (guided by the render instead of the frame, which a saved scene does not hold). */
        snf_render_request rq;
        snf_render_output ro;
        snf_scene *loaded = NULL;
        size_t bytes = 0;
        uint8_t *blob, *again = (uint8_t *)malloc(px * 3);
        double p;
        rq = request_frame(0, 1.0f);
        rq.flags = SNF_RENDER_CLEAR_SCENE_ONLY;
        ro = output_dehazed(img, s.width, s.height);
        REQUIRE_OK(snf_scene_render(scene, &rq, &ro));
        REQUIRE_OK(snf_scene_save_to_memory(scene, NULL, 0, &bytes));
        blob = (uint8_t *)malloc(bytes);
        REQUIRE_OK(snf_scene_save_to_memory(scene, blob, bytes, &bytes));
        REQUIRE_OK(snf_scene_load_from_memory(engine, blob, bytes, &loaded));
        ro.dehazed.data = again;
        REQUIRE_OK(snf_scene_render(loaded, &rq, &ro));
        p = psnr_rgb8(img, again, px * 3);
        printf("loaded scene: frame 0's clear scene at %ux%u, %.2f dB against the scene's before saving\n", s.width,
               s.height, p);
        CHECK(p > 30.0, "the loaded scene renders frame 0 as before: %.2f dB", p);
        snf_scene_destroy(loaded);
        free(blob);
        free(again);
    }
    {
        /* A new camera at the input size renders at it; one fitted pixel larger is refused. */
        snf_render_request rq;
        snf_render_output ro;
        snf_camera cam = camera_of(&s, 0);
        rq = request_frame(-1, 0.5f);
        rq.camera = &cam;
        ro = output_dehazed(NULL, s.width, s.height);
        ro.foggy = rgb8_out(img, s.width, s.height);
        REQUIRE_OK(snf_scene_render(scene, &rq, &ro));
        cam.width = s.width + factor;
        ro.foggy.width = cam.width;
        EXPECT_STATUS(snf_scene_render(scene, &rq, &ro), SNF_ERROR_INVALID_ARGUMENT);
    }
    free(img);
    free(depth);
    free(trans);
    free(rel);
    snf_scene_destroy(scene);
    destroy_engine_validated(engine);
    free_test_scene(&s);
    return checks_result("resolution");
}
