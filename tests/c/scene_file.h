/* Reads the test scene the Rust test driver writes (ffi/tests/c_abi.rs: write_scene_file):
 * synthetic foggy frames with their clear frames, depth and fog truth, as raw arrays. */
#ifndef SNF_TEST_SCENE_FILE_H
#define SNF_TEST_SCENE_FILE_H

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct test_frame {
    double fx, fy, cx, cy;
    double pose[16];
    uint32_t holdout;
    uint8_t *foggy; /* RGB8 */
    uint8_t *clear; /* RGB8 */
    float *depth;   /* metres */
} test_frame;

typedef struct test_scene {
    uint32_t frames, width, height;
    double sigma_p, airlight[3];
    test_frame *frame;
} test_scene;

static inline int read_exact(FILE *f, void *dst, size_t n) { return fread(dst, 1, n, f) == n; }

static inline void free_test_scene(test_scene *s) {
    uint32_t i;
    if (!s->frame) return;
    for (i = 0; i < s->frames; ++i) {
        free(s->frame[i].foggy);
        free(s->frame[i].clear);
        free(s->frame[i].depth);
    }
    free(s->frame);
    s->frame = NULL;
}

/* Returns 1 on success. */
static inline int read_test_scene(const char *path, test_scene *s) {
    char magic[4];
    uint32_t head[5];
    uint32_t i;
    size_t px;
    int ok = 1;
    FILE *f = fopen(path, "rb");
    memset(s, 0, sizeof *s);
    if (!f) return 0;
    if (!read_exact(f, magic, 4) || memcmp(magic, "SNFT", 4) != 0 || !read_exact(f, head, sizeof head) ||
        head[0] != 1 || !read_exact(f, &s->sigma_p, 8) || !read_exact(f, s->airlight, 24)) {
        fclose(f);
        return 0;
    }
    s->frames = head[1];
    s->width = head[2];
    s->height = head[3];
    px = (size_t)s->width * s->height;
    s->frame = (test_frame *)calloc(s->frames, sizeof(test_frame));
    for (i = 0; ok && i < s->frames; ++i) {
        test_frame *t = &s->frame[i];
        uint32_t pad;
        t->foggy = (uint8_t *)malloc(px * 3);
        t->clear = (uint8_t *)malloc(px * 3);
        t->depth = (float *)malloc(px * sizeof(float));
        ok = read_exact(f, &t->fx, 8) && read_exact(f, &t->fy, 8) && read_exact(f, &t->cx, 8) &&
             read_exact(f, &t->cy, 8) && read_exact(f, t->pose, sizeof t->pose) && read_exact(f, &t->holdout, 4) &&
             read_exact(f, &pad, 4) && read_exact(f, t->foggy, px * 3) && read_exact(f, t->clear, px * 3) &&
             read_exact(f, t->depth, px * sizeof(float));
    }
    fclose(f);
    if (!ok) free_test_scene(s);
    return ok;
}

/* PSNR (dB) of two RGB8 images. */
static inline double psnr_rgb8(const uint8_t *a, const uint8_t *b, size_t n) {
    double se = 0.0, mse;
    size_t i;
    for (i = 0; i < n; ++i) {
        double d = ((double)a[i] - (double)b[i]) / 255.0;
        se += d * d;
    }
    mse = se / (double)n;
    return mse > 0.0 ? -10.0 * log10(mse) : 99.0;
}

#endif
