/* The C ABI end to end, in C99: a scene from generated foggy frames, a brief fit, dehazed
 * renders checked against the clear frames, the fog estimate, save/load (file and memory), and
 * every error path. Run by ffi/tests/c_abi.rs (also under valgrind, with fewer steps).
 *
 * usage: abi_test SCENE_FILE OUT_DIR STEPS [--floors]
 * With --floors the fit must reach quality floors (dehazed closer to clear than the input,
 * fog within bounds); without, only correctness and error handling are checked. */
#include "scatternerf.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "test_support.h"

typedef struct fit_watch {
    uint32_t calls;
    uint32_t cancel_at;          /* cancel on this call (0: never) */
    snf_counters first, last;    /* counters at the first and last callback */
    double first_loss, last_loss;
    int non_finite;
} fit_watch;

static int on_progress(const snf_progress *p, void *user) {
    fit_watch *w = (fit_watch *)user;
    snf_counters c;
    memset(&c, 0, sizeof c);
    c.struct_size = sizeof c;
    snf_counters_get(&c);
    if (w->calls == 0) {
        w->first = c;
        w->first_loss = p->loss;
    }
    w->last = c;
    w->last_loss = p->loss;
    if (!isfinite(p->loss)) w->non_finite = 1;
    w->calls++;
    return w->cancel_at != 0 && w->calls >= w->cancel_at;
}

static void error_paths_without_scene(void) {
    snf_engine *e = (snf_engine *)1;
    snf_engine_config ec;
    snf_counters c;
    snf_device_info info;
    uint32_t n = 0;
    EXPECT_STATUS(snf_engine_create(NULL, NULL), SNF_ERROR_INVALID_ARGUMENT);
    memset(&ec, 0, sizeof ec);
    ec.struct_size = sizeof ec - 4;
    EXPECT_STATUS(snf_engine_create(&ec, &e), SNF_ERROR_INVALID_ARGUMENT);
    CHECK(e == NULL, "a failed create must null its output");
    CHECK(strstr(snf_last_error(), "struct_size") != NULL, "message names the field: %s", snf_last_error());
    ec.struct_size = sizeof ec;
    ec.device_index = -7;
    EXPECT_STATUS(snf_engine_create(&ec, &e), SNF_ERROR_INVALID_ARGUMENT);
    ec.device_index = 9999;
    {
        snf_status st = snf_engine_create(&ec, &e);
        CHECK(st == SNF_ERROR_NO_DEVICE || st == SNF_ERROR_INVALID_ARGUMENT, "device 9999: %s", snf_status_name(st));
    }
    EXPECT_STATUS(snf_counters_get(NULL), SNF_ERROR_INVALID_ARGUMENT);
    c.struct_size = 3;
    EXPECT_STATUS(snf_counters_get(&c), SNF_ERROR_INVALID_ARGUMENT);
    EXPECT_STATUS(snf_device_count(NULL), SNF_ERROR_INVALID_ARGUMENT);
    REQUIRE_OK(snf_device_count(&n));
    CHECK(n >= 1, "at least one device");
    info.struct_size = sizeof info;
    EXPECT_STATUS(snf_device_get_info(n, &info), SNF_ERROR_INVALID_ARGUMENT);
    REQUIRE_OK(snf_device_get_info(0, &info));
    CHECK(strlen(info.name) > 0, "device 0 has a name");
    EXPECT_STATUS(snf_scene_fit(NULL, NULL, NULL), SNF_ERROR_INVALID_ARGUMENT);
    EXPECT_STATUS(snf_scene_render(NULL, NULL, NULL), SNF_ERROR_INVALID_ARGUMENT);
    EXPECT_STATUS(snf_scene_add_frame(NULL, NULL), SNF_ERROR_INVALID_ARGUMENT);
    EXPECT_STATUS(snf_scene_fog_estimate(NULL, NULL), SNF_ERROR_INVALID_ARGUMENT);
    EXPECT_STATUS(snf_scene_save(NULL, "x"), SNF_ERROR_INVALID_ARGUMENT);
    EXPECT_STATUS(snf_pose_from_opencv(NULL, NULL), SNF_ERROR_INVALID_ARGUMENT);
    snf_scene_destroy(NULL);
    snf_engine_destroy(NULL);
    CHECK(strcmp(snf_status_name(SNF_CANCELLED), "SNF_CANCELLED") == 0, "status names");
    CHECK(strcmp(snf_status_name(12345), "SNF_STATUS_UNKNOWN") == 0, "unknown status name");
}

static snf_scene_config scene_config(const test_scene *s, uint32_t quick) {
    snf_scene_config c;
    memset(&c, 0, sizeof c);
    c.struct_size = sizeof c;
    c.max_frames = s->frames;
    c.max_width = s->width;
    c.max_height = s->height;
    c.memory_budget = 256u << 20;
    c.medium = SNF_MEDIUM_AUTO;
    c.rays_per_step = quick ? 64 : 256;
    c.samples_per_ray = quick ? 8 : 32;
    c.grid_levels = quick ? 2 : 8;
    c.grid_log2_table = quick ? 10 : 14;
    c.grid_max_resolution = quick ? 32 : 256;
    c.mlp_width = quick ? 16 : 32;
    c.seed = 1;
    return c;
}

int main(int argc, char **argv) {
    test_scene s;
    snf_engine *engine = NULL;
    snf_scene *scene = NULL, *loaded = NULL, *from_memory = NULL;
    snf_engine_config ec;
    snf_scene_config sc;
    snf_footprint fp;
    snf_fit_options fo;
    snf_fit_result fr;
    snf_fog_estimate fog;
    snf_counters after_create;
    fit_watch watch;
    uint32_t steps, i, n_test = 0, count = 0;
    size_t px, saved_size = 0;
    uint8_t *img, *img2, *saved;
    double psnr_dehazed = 0.0, psnr_input = 0.0, psnr_render = 0.0;
    int floors, quick;
    char path[4096];

    if (argc < 4) {
        fprintf(stderr, "usage: %s SCENE_FILE OUT_DIR STEPS [--floors]\n", argv[0]);
        return 2;
    }
    steps = (uint32_t)atoi(argv[3]);
    floors = argc > 4 && strcmp(argv[4], "--floors") == 0;
    quick = steps < 50;
    if (!read_test_scene(argv[1], &s)) {
        fprintf(stderr, "cannot read %s\n", argv[1]);
        return 2;
    }
    px = (size_t)s.width * s.height;
    CHECK(snf_version() == SNF_VERSION, "library %u vs header %u", snf_version(), (unsigned)SNF_VERSION);
    CHECK(strlen(snf_version_string()) >= 5, "version string");
    error_paths_without_scene();

    memset(&ec, 0, sizeof ec);
    ec.struct_size = sizeof ec;
    ec.device_index = -1;
    ec.flags = SNF_ENGINE_QUIET | (getenv("SNF_VALIDATION") ? SNF_ENGINE_VALIDATION : 0);
    REQUIRE_OK(snf_engine_create(&ec, &engine));

    /* Footprint before allocation; a budget too small is refused with the footprint filled. */
    sc = scene_config(&s, quick);
    memset(&fp, 0, sizeof fp);
    fp.struct_size = sizeof fp;
    REQUIRE_OK(snf_scene_plan(engine, &sc, &fp));
    CHECK(fp.item_count > 10 && fp.total_bytes > 0 && fp.total_bytes <= sc.memory_budget, "footprint %u items, %llu B",
          fp.item_count, (unsigned long long)fp.total_bytes);
    {
        uint64_t sum = 0;
        for (i = 0; i < fp.item_count; ++i) sum += fp.items[i].bytes;
        CHECK(sum == fp.total_bytes, "items sum to the total");
        printf("footprint: %u buffers, %.2f MiB (largest: %s)\n", fp.item_count, fp.total_bytes / 1048576.0, fp.items[1].name);
    }
    sc.memory_budget = 1u << 16;
    EXPECT_STATUS(snf_scene_create(engine, &sc, &fp, &scene), SNF_ERROR_OUT_OF_BUDGET);
    CHECK(scene == NULL && fp.total_bytes > fp.budget_bytes, "over budget: %llu > %llu",
          (unsigned long long)fp.total_bytes, (unsigned long long)fp.budget_bytes);
    sc = scene_config(&s, quick);
    sc.struct_size = 8;
    EXPECT_STATUS(snf_scene_create(engine, &sc, NULL, &scene), SNF_ERROR_INVALID_ARGUMENT);
    sc = scene_config(&s, quick);
    sc.max_frames = 0;
    EXPECT_STATUS(snf_scene_create(engine, &sc, NULL, &scene), SNF_ERROR_INVALID_ARGUMENT);
    sc = scene_config(&s, quick);
    sc.medium = 42;
    EXPECT_STATUS(snf_scene_create(engine, &sc, NULL, &scene), SNF_ERROR_INVALID_ARGUMENT);
    sc = scene_config(&s, quick);
    sc.rays_per_step = 100;
    EXPECT_STATUS(snf_scene_create(engine, &sc, NULL, &scene), SNF_ERROR_INVALID_ARGUMENT);
    sc = scene_config(&s, quick);
    REQUIRE_OK(snf_scene_create(engine, &sc, &fp, &scene));
    after_create.struct_size = sizeof after_create;
    REQUIRE_OK(snf_counters_get(&after_create));

    /* Fitting or rendering an empty scene is refused. */
    memset(&fo, 0, sizeof fo);
    fo.struct_size = sizeof fo;
    fo.steps = steps;
    EXPECT_STATUS(snf_scene_fit(scene, &fo, NULL), SNF_ERROR_DATA);
    {
        uint8_t one[3];
        snf_render_request rq = request_frame(0, 1.0f);
        snf_render_output ro = output_dehazed(one, 1, 1);
        EXPECT_STATUS(snf_scene_render(scene, &rq, &ro), SNF_ERROR_STATE);
    }

    /* Bad frames. */
    {
        snf_frame f = frame_of(&s, 0);
        f.struct_size = 0;
        EXPECT_STATUS(snf_scene_add_frame(scene, &f), SNF_ERROR_INVALID_ARGUMENT);
        f = frame_of(&s, 0);
        f.camera.pose[0] = 2.0; /* scaled rotation: not rigid */
        EXPECT_STATUS(snf_scene_add_frame(scene, &f), SNF_ERROR_INVALID_ARGUMENT);
        CHECK(strstr(snf_last_error(), "pose") != NULL, "message names the pose: %s", snf_last_error());
        f = frame_of(&s, 0);
        f.camera.pose[3] = NAN;
        EXPECT_STATUS(snf_scene_add_frame(scene, &f), SNF_ERROR_INVALID_ARGUMENT);
        f = frame_of(&s, 0);
        f.image.width = s.width - 1;
        EXPECT_STATUS(snf_scene_add_frame(scene, &f), SNF_ERROR_INVALID_ARGUMENT);
        f = frame_of(&s, 0);
        f.image.format = 99;
        EXPECT_STATUS(snf_scene_add_frame(scene, &f), SNF_ERROR_INVALID_ARGUMENT);
        f = frame_of(&s, 0);
        f.image.row_stride = 5;
        EXPECT_STATUS(snf_scene_add_frame(scene, &f), SNF_ERROR_INVALID_ARGUMENT);
        f = frame_of(&s, 0);
        f.camera.fx = -1.0;
        EXPECT_STATUS(snf_scene_add_frame(scene, &f), SNF_ERROR_INVALID_ARGUMENT);
        f = frame_of(&s, 0);
        f.image.data = NULL;
        EXPECT_STATUS(snf_scene_add_frame(scene, &f), SNF_ERROR_INVALID_ARGUMENT);
        f = frame_of(&s, 0);
        f.depth.format = SNF_FORMAT_RGB8;
        EXPECT_STATUS(snf_scene_add_frame(scene, &f), SNF_ERROR_INVALID_ARGUMENT);
    }
    for (i = 0; i < s.frames; ++i) {
        snf_frame f = frame_of(&s, i);
        REQUIRE_OK(snf_scene_add_frame(scene, &f));
        n_test += s.frame[i].holdout;
    }
    {
        snf_frame f = frame_of(&s, 0);
        EXPECT_STATUS(snf_scene_add_frame(scene, &f), SNF_ERROR_INVALID_ARGUMENT); /* full */
    }
    REQUIRE_OK(snf_scene_frame_count(scene, &count));
    CHECK(count == s.frames, "%u frames", count);

    /* Options errors, then the fit, watching the counters from the callback. */
    fo.steps = 0;
    EXPECT_STATUS(snf_scene_fit(scene, &fo, NULL), SNF_ERROR_INVALID_ARGUMENT);
    fo.struct_size = 4;
    fo.steps = steps;
    EXPECT_STATUS(snf_scene_fit(scene, &fo, NULL), SNF_ERROR_INVALID_ARGUMENT);
    memset(&watch, 0, sizeof watch);
    fo.struct_size = sizeof fo;
    fo.steps = steps;
    fo.progress = on_progress;
    fo.user_data = &watch;
    memset(&fr, 0, sizeof fr);
    fr.struct_size = sizeof fr;
    REQUIRE_OK(snf_scene_fit(scene, &fo, &fr));
    printf("fit: %u steps in %.2f s, loss %.5f -> %.5f, %u callbacks\n", fr.steps, fr.seconds, watch.first_loss,
           watch.last_loss, watch.calls);
    CHECK(fr.steps == steps && fr.cancelled == 0, "steps %u of %u", fr.steps, steps);
    CHECK(watch.calls >= 1 && !watch.non_finite, "callbacks %u, non-finite %d", watch.calls, watch.non_finite);
    CHECK(watch.last.vulkan_objects == watch.first.vulkan_objects, "the fitting loop created %llu Vulkan objects",
          (unsigned long long)(watch.last.vulkan_objects - watch.first.vulkan_objects));
    if (floors) CHECK(watch.last_loss < watch.first_loss / 2.0, "loss %.5f -> %.5f", watch.first_loss, watch.last_loss);

    /* Cancel from the callback: SNF_CANCELLED, the state reached is kept. */
    memset(&watch, 0, sizeof watch);
    watch.cancel_at = 1;
    EXPECT_STATUS(snf_scene_fit(scene, &fo, &fr), SNF_CANCELLED);
    CHECK(fr.cancelled == 1 && watch.calls == 1 && fr.steps > steps, "cancelled %u after %u calls at step %u",
          fr.cancelled, watch.calls, fr.steps);

    /* Fog. */
    fog.struct_size = sizeof fog;
    REQUIRE_OK(snf_scene_fog_estimate(scene, &fog));
    printf("fog: medium %u, sigma_p %.4f (truth %.4f), airlight %.3f %.3f %.3f (truth %.3f %.3f %.3f), visibility %.1f\n",
           fog.medium, fog.sigma_p, s.sigma_p, fog.airlight[0], fog.airlight[1], fog.airlight[2], s.airlight[0],
           s.airlight[1], s.airlight[2], fog.visibility);
    CHECK(fog.medium != SNF_MEDIUM_AUTO && isfinite(fog.sigma_p) && fog.sigma_p >= 0.0, "fog estimate finite");
    if (floors) {
        CHECK(fog.medium == SNF_MEDIUM_HOMOGENEOUS, "auto picks homogeneous for homogeneous fog: %u", fog.medium);
        CHECK(fabs(fog.sigma_p - s.sigma_p) < 0.3 * s.sigma_p, "sigma_p %.4f vs %.4f", fog.sigma_p, s.sigma_p);
        for (i = 0; i < 3; ++i) CHECK(fabs(fog.airlight[i] - s.airlight[i]) < 0.1, "airlight[%u]", i);
        CHECK(fabs(fog.visibility - 3.0 / fog.sigma_p) < 1e-9 * fog.visibility, "visibility = 3 / sigma_p");
        CHECK(fabs(fog.sigma_measured - s.sigma_p) < 0.3 * s.sigma_p, "measured sigma_p %.4f vs %.4f", fog.sigma_measured,
              s.sigma_p);
    }
    printf("fog reason: %s\n", fog.reason);
    CHECK(strlen(fog.reason) > 0 && strlen(fog.reason) < sizeof fog.reason, "the fog estimate says why");

    /* Renders of held-out frames against their clear frames. */
    img = (uint8_t *)malloc(px * 3);
    img2 = (uint8_t *)malloc(px * 3);
    for (i = 0; i < s.frames; ++i) {
        snf_render_request rq = request_frame((int32_t)i, 1.0f);
        snf_render_output ro = output_dehazed(img, s.width, s.height);
        float *depth = (float *)malloc(px * sizeof(float));
        float *trans = (float *)malloc(px * sizeof(float));
        size_t k;
        int finite = 1;
        if (!s.frame[i].holdout) {
            free(depth);
            free(trans);
            continue;
        }
        ro.depth.format = SNF_FORMAT_F32;
        ro.depth.width = s.width;
        ro.depth.height = s.height;
        ro.depth.data = depth;
        ro.transmission = ro.depth;
        ro.transmission.data = trans;
        REQUIRE_OK(snf_scene_render(scene, &rq, &ro));
        for (k = 0; k < px; ++k) finite &= isfinite(depth[k]) && trans[k] >= 0.0f && trans[k] <= 1.0f;
        CHECK(finite, "depth finite, transmission in [0, 1]");
        psnr_dehazed += psnr_rgb8(img, s.frame[i].clear, px * 3) / n_test;
        rq.flags = SNF_RENDER_CLEAR_SCENE_ONLY;
        ro.depth.data = NULL;
        ro.transmission.data = NULL;
        REQUIRE_OK(snf_scene_render(scene, &rq, &ro));
        psnr_render += psnr_rgb8(img, s.frame[i].clear, px * 3) / n_test;
        psnr_input += psnr_rgb8(s.frame[i].foggy, s.frame[i].clear, px * 3) / n_test;
        free(depth);
        free(trans);
    }
    printf("held-out PSNR vs clear: dehazed %.2f dB, clear scene alone %.2f dB, foggy input %.2f dB\n", psnr_dehazed,
           psnr_render, psnr_input);
    if (floors) CHECK(psnr_dehazed > psnr_input + 1.0, "dehazed %.2f vs input %.2f", psnr_dehazed, psnr_input);

    /* The fog the dehazed renders went through, measured on the frames' depth at the first. */
    REQUIRE_OK(snf_scene_fog_estimate(scene, &fog));
    printf("dehaze fog: sigma_p %.4f (rel. std %.3f), scale height %g, airlight %.4f %.4f %.4f\n", fog.dehaze_sigma_p,
           fog.dehaze_sigma_rel_std, fog.dehaze_scale_height, fog.dehaze_airlight[0], fog.dehaze_airlight[1],
           fog.dehaze_airlight[2]);
    CHECK(isnan(fog.dehaze_sigma_p) == isnan(fog.dehaze_scale_height), "dehaze fog fields agree");
    CHECK(isnan(fog.dehaze_sigma_p) == isnan(fog.dehaze_airlight[0]), "dehaze airlight with its fog");
    if (floors) {
        CHECK(fabs(fog.dehaze_sigma_p - s.sigma_p) < 0.3 * s.sigma_p && fog.dehaze_sigma_rel_std > 0.0,
              "dehaze sigma_p %.4f vs %.4f", fog.dehaze_sigma_p, s.sigma_p);
        CHECK(isinf(fog.dehaze_scale_height) && fog.dehaze_up[1] == 0.0 && fog.dehaze_base == 0.0,
              "a homogeneous fog: scale height %g", fog.dehaze_scale_height);
        for (i = 0; i < 3; ++i)
            CHECK(fabs(fog.dehaze_airlight[i] - s.airlight[i]) < 0.02, "dehaze airlight[%u] %.4f vs %.4f", i,
                  fog.dehaze_airlight[i], s.airlight[i]);
    }

    /* Render errors; a new camera equal to frame 0's renders frame 0 exactly. */
    {
        snf_render_request rq = request_frame(0, 1.0f);
        snf_render_output ro = output_dehazed(img, s.width, s.height);
        snf_camera cam = camera_of(&s, 0);
        ro.dehazed.width = s.width + 1;
        EXPECT_STATUS(snf_scene_render(scene, &rq, &ro), SNF_ERROR_INVALID_ARGUMENT);
        ro = output_dehazed(img, s.width, s.height);
        rq.frame = (int32_t)s.frames;
        EXPECT_STATUS(snf_scene_render(scene, &rq, &ro), SNF_ERROR_INVALID_ARGUMENT);
        rq.frame = -1;
        EXPECT_STATUS(snf_scene_render(scene, &rq, &ro), SNF_ERROR_INVALID_ARGUMENT); /* no camera */
        rq.fog_scale = NAN;
        rq.frame = 0;
        EXPECT_STATUS(snf_scene_render(scene, &rq, &ro), SNF_ERROR_INVALID_ARGUMENT);
        rq = request_frame(0, 1.0f);
        rq.flags = 0x80;
        EXPECT_STATUS(snf_scene_render(scene, &rq, &ro), SNF_ERROR_INVALID_ARGUMENT);
        rq.flags = 0;
        REQUIRE_OK(snf_scene_render(scene, &rq, &ro));
        memcpy(img2, img, px * 3);
        rq.flags = SNF_RENDER_CLEAR_SCENE_ONLY;
        REQUIRE_OK(snf_scene_render(scene, &rq, &ro));
        CHECK(memcmp(img, img2, px * 3) != 0, "an added frame is dehazed through its own pixels by default");
        rq.frame = -1;
        rq.camera = &cam;
        ro = output_dehazed(img2, s.width, s.height);
        REQUIRE_OK(snf_scene_render(scene, &rq, &ro));
        CHECK(memcmp(img, img2, px * 3) == 0, "a new camera at frame 0's pose renders frame 0");
        cam.width = s.width * 2;
        EXPECT_STATUS(snf_scene_render(scene, &rq, &ro), SNF_ERROR_INVALID_ARGUMENT); /* over max size */
    }

    /* Adding frames, fitting (twice), rendering, dehazing and reading the fog allocated no device
     * buffer and created no Vulkan object: everything was made by snf_scene_create(). */
    {
        snf_counters now;
        now.struct_size = sizeof now;
        REQUIRE_OK(snf_counters_get(&now));
        CHECK(now.device_buffers == after_create.device_buffers, "%llu device buffers allocated after creation",
              (unsigned long long)(now.device_buffers - after_create.device_buffers));
        CHECK(now.vulkan_objects == after_create.vulkan_objects, "%llu Vulkan objects created after creation",
              (unsigned long long)(now.vulkan_objects - after_create.vulkan_objects));
    }

    /* Save and load: memory (size query, too small, round trip) and file; corrupt data. */
    EXPECT_STATUS(snf_scene_save_to_memory(scene, NULL, 0, NULL), SNF_ERROR_INVALID_ARGUMENT);
    REQUIRE_OK(snf_scene_save_to_memory(scene, NULL, 0, &saved_size));
    CHECK(saved_size > 1000, "saved size %zu", saved_size);
    saved = (uint8_t *)malloc(saved_size);
    EXPECT_STATUS(snf_scene_save_to_memory(scene, saved, saved_size - 1, &saved_size), SNF_ERROR_BUFFER_TOO_SMALL);
    REQUIRE_OK(snf_scene_save_to_memory(scene, saved, saved_size, &saved_size));
    REQUIRE_OK(snf_scene_load_from_memory(engine, saved, saved_size, &from_memory));
    snprintf(path, sizeof path, "%s/scene.snf", argv[2]);
    REQUIRE_OK(snf_scene_save(scene, path));
    REQUIRE_OK(snf_scene_load(engine, path, &loaded));
    {
        snf_render_request rq = request_frame(0, 1.0f);
        snf_render_output ro = output_dehazed(img2, s.width, s.height);
        snf_fog_estimate f2;
        REQUIRE_OK(snf_scene_render(loaded, &rq, &ro));
        CHECK(memcmp(img, img2, px * 3) == 0, "the loaded scene renders what was saved");
        memset(img2, 0, px * 3);
        REQUIRE_OK(snf_scene_render(from_memory, &rq, &ro));
        CHECK(memcmp(img, img2, px * 3) == 0, "the scene loaded from memory renders what was saved");
        f2.struct_size = sizeof f2;
        REQUIRE_OK(snf_scene_fog_estimate(loaded, &f2));
        CHECK(f2.sigma_p == fog.sigma_p && f2.medium == fog.medium, "loaded fog estimate");
        CHECK(isnan(f2.sigma_measured) && strncmp(f2.reason, "loaded", 6) == 0, "a loaded scene measured nothing: %s",
              f2.reason);
        CHECK(isnan(f2.dehaze_sigma_p) && isnan(f2.dehaze_scale_height), "a loaded scene measured no dehaze fog");
        EXPECT_STATUS(snf_scene_fit(loaded, &fo, NULL), SNF_ERROR_STATE);
    }
    saved[saved_size / 2] ^= 0x5a;
    {
        snf_scene *bad = NULL;
        EXPECT_STATUS(snf_scene_load_from_memory(engine, saved, saved_size, &bad), SNF_ERROR_DATA);
        CHECK(bad == NULL, "no scene from corrupt data");
        EXPECT_STATUS(snf_scene_load_from_memory(engine, saved, 10, &bad), SNF_ERROR_DATA);
        snprintf(path, sizeof path, "%s/does-not-exist.snf", argv[2]);
        EXPECT_STATUS(snf_scene_load(engine, path, &bad), SNF_ERROR_IO);
    }

    free(saved);
    free(img);
    free(img2);
    snf_scene_destroy(loaded);
    snf_scene_destroy(from_memory);
    snf_scene_destroy(scene);
    destroy_engine_validated(engine);
    free_test_scene(&s);
    return checks_result("C ABI");
}
