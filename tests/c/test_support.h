/* What the C test programs share: the check macros (a failed CHECK counts in `failures` and the
 * program goes on; REQUIRE_OK ends it), a test frame as an snf_frame, and render requests and
 * outputs. */
#ifndef SNF_TEST_SUPPORT_H
#define SNF_TEST_SUPPORT_H

#include "scatternerf.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "scene_file.h"

static int failures = 0;

#define CHECK(cond, ...)                                                        \
    do {                                                                        \
        if (!(cond)) {                                                          \
            fprintf(stderr, "FAIL %s:%d: %s: ", __FILE__, __LINE__, #cond);      \
            fprintf(stderr, __VA_ARGS__);                                       \
            fprintf(stderr, " (last error: %s)\n", snf_last_error());           \
            ++failures;                                                         \
        }                                                                       \
    } while (0)

#define EXPECT_STATUS(call, want)                                                            \
    do {                                                                                     \
        snf_status got_ = (call);                                                            \
        CHECK(got_ == (want), "%s returned %s, expected %s", #call, snf_status_name(got_),   \
              snf_status_name(want));                                                        \
        if ((want) < 0) CHECK(strlen(snf_last_error()) > 0, "no message for %s", #call);     \
    } while (0)

#define REQUIRE_OK(call)                                                                         \
    do {                                                                                         \
        snf_status got_ = (call);                                                                \
        if (got_ != SNF_OK) {                                                                    \
            fprintf(stderr, "FATAL %s:%d: %s: %s: %s\n", __FILE__, __LINE__, #call,              \
                    snf_status_name(got_), snf_last_error());                                    \
            exit(2);                                                                             \
        }                                                                                        \
    } while (0)

static inline snf_camera camera_of(const test_scene *s, uint32_t i) {
    snf_camera c;
    memset(&c, 0, sizeof c);
    c.struct_size = sizeof c;
    c.width = s->width;
    c.height = s->height;
    c.fx = s->frame[i].fx;
    c.fy = s->frame[i].fy;
    c.cx = s->frame[i].cx;
    c.cy = s->frame[i].cy;
    memcpy(c.pose, s->frame[i].pose, sizeof c.pose);
    return c;
}

static inline snf_frame frame_of(const test_scene *s, uint32_t i) {
    snf_frame f;
    memset(&f, 0, sizeof f);
    f.struct_size = sizeof f;
    f.flags = s->frame[i].holdout ? SNF_FRAME_HOLDOUT : 0;
    f.camera = camera_of(s, i);
    f.image.format = SNF_FORMAT_RGB8;
    f.image.width = s->width;
    f.image.height = s->height;
    f.image.data = s->frame[i].foggy;
    f.depth.format = SNF_FORMAT_F32;
    f.depth.width = s->width;
    f.depth.height = s->height;
    f.depth.data = s->frame[i].depth;
    return f;
}

static inline snf_image rgb8_out(uint8_t *data, uint32_t w, uint32_t h) {
    snf_image im;
    memset(&im, 0, sizeof im);
    im.format = SNF_FORMAT_RGB8;
    im.width = w;
    im.height = h;
    im.data = data;
    return im;
}

static inline snf_render_request request_frame(int32_t frame, float fog_scale) {
    snf_render_request r;
    memset(&r, 0, sizeof r);
    r.struct_size = sizeof r;
    r.frame = frame;
    r.fog_scale = fog_scale;
    return r;
}

static inline snf_render_output output_dehazed(uint8_t *dehazed, uint32_t w, uint32_t h) {
    snf_render_output o;
    memset(&o, 0, sizeof o);
    o.struct_size = sizeof o;
    o.dehazed = rgb8_out(dehazed, w, h);
    return o;
}

/* Checks that the engine's validation layer reported nothing, then destroys the engine. */
static inline void destroy_engine_validated(snf_engine *engine) {
    uint32_t errors = 1, warnings = 0;
    REQUIRE_OK(snf_engine_validation_messages(engine, &errors, &warnings));
    CHECK(errors == 0 && warnings == 0, "validation: %u errors, %u warnings", errors, warnings);
    snf_engine_destroy(engine);
}

/* The program's exit status: 1 (saying how many) if any check failed, else 0 ("all WHAT checks
 * passed"). */
static inline int checks_result(const char *what) {
    if (failures) {
        fprintf(stderr, "%d %s checks failed\n", failures, what);
        return 1;
    }
    printf("all %s checks passed\n", what);
    return 0;
}

#endif
