#version 450
#extension GL_GOOGLE_include_directive : require
#define GRAD_BINDING 8
#include "grad_add.glsl"
// field_head_backward: gradients through field_head. Per sample: d raw density
// = d sigma_c * sigma_c (zero above the exponent clamp) into column 0 of the density MLP's
// output gradients, d c_c into the colour MLP's output gradients. The medium and background
// parameters are shared by every sample, so their gradients are summed per workgroup
// (shared-memory tree, fixed order) into partials[workgroup][8]; reduce_partials adds them:
//   d log sigma_p += d sigma_p * sigma_p (samples and tails), d c_p logit += d c_p c_p (1 - c_p),
//   d bg logit += d c_bg bg (1 - bg).
// MEDIUM 2: d log sigma_p of each sample (and of the tail, by the ray's last sample) is spread
// over its 8 grid vertices with atomic adds into grads (grad_add.glsl: float atomics, a
// compare-and-swap loop, or the deterministic mode's fixed-point accumulator);
// partials slot 0 stays 0. Its c_p logit gradient goes both to the global logits (partials)
// and, spread the same way, to the vertices of the airlight offset planes 1..3.
//
// Dispatch: one invocation per sample. Bindings: 0 density_out (read), 1 sample_grads (read),
// 2 ray_grads (read), 3 params (read), 4 color_out_grads (write), 5 density_out_grads
// (write, column 0), 6 partials (write), 7 positions (read), 8 grads (read-write).
// Specialization: 0 WG, 1 SAMPLES, 2 MEDIUM.
// Push: samples, d_stride, c_stride, medium_offset, grid_offset, grid.
layout(constant_id = 0) const int WG = 64;
layout(constant_id = 1) const int SAMPLES = 32;
layout(constant_id = 2) const int MEDIUM = 1;
layout(local_size_x_id = 0) in;

#include "field_head.glsl"

layout(std430, set = 0, binding = 0) readonly buffer DOut { float d_out[]; };
layout(std430, set = 0, binding = 1) readonly buffer SGrads { float sg[]; };
layout(std430, set = 0, binding = 2) readonly buffer RGrads { float rg[]; };
layout(std430, set = 0, binding = 3) readonly buffer Params { float params[]; };
layout(std430, set = 0, binding = 4) writeonly buffer CGrads { float c_grads[]; };
layout(std430, set = 0, binding = 5) writeonly buffer DGrads { float d_grads[]; };
layout(std430, set = 0, binding = 6) writeonly buffer Partials { float partials[]; };
layout(std430, set = 0, binding = 7) readonly buffer Pos { float pos[]; };

layout(push_constant) uniform Push {
    uint samples;
    uint d_stride;
    uint c_stride;
    uint medium_offset;
    uint grid_offset;
    uint grid;
} pc;

shared float part[8][WG];

float sigmoid(float x) { return 1.0 / (1.0 + exp(-x)); }

void main() {
    uint s = gl_GlobalInvocationID.x;
    uint lid = gl_LocalInvocationID.x;
    float acc[8] = float[8](0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    if (s < pc.samples) {
        uint m = pc.medium_offset;
        uint g = s * 8u;
        float x = d_out[s * pc.d_stride] + DENSITY_SHIFT;
        d_grads[s * pc.d_stride] = x < DENSITY_EXP_MAX ? sg[g] * exp(x) : 0.0;
        for (uint c = 0u; c < 3u; ++c) c_grads[s * pc.c_stride + c] = sg[g + 1u + c];
        for (uint c = 3u; c < pc.c_stride; ++c) c_grads[s * pc.c_stride + c] = 0.0;
        bool last = s % uint(SAMPLES) == uint(SAMPLES - 1);
        uint rb = (s / uint(SAMPLES)) * 8u;
        if (MEDIUM != 0) {
            vec3 u = vec3(pos[3u * s], pos[3u * s + 1u], pos[3u * s + 2u]);
            uint plane = pc.grid * pc.grid * pc.grid;
            vec3 logit = vec3(params[m + 1u], params[m + 2u], params[m + 3u]);
            if (MEDIUM == 2) {
                for (uint k = 0u; k < 8u; ++k) {
                    uint idx;
                    float w;
                    medium_corner(pc.grid, u, k, idx, w);
                    for (uint c = 0u; c < 3u; ++c) logit[c] += w * params[pc.grid_offset + (1u + c) * plane + idx];
                }
            }
            vec3 cp = vec3(sigmoid(logit.r), sigmoid(logit.g), sigmoid(logit.b));
            float d_sigma = sg[g + 4u];
            vec3 d_cp = vec3(sg[g + 5u], sg[g + 6u], sg[g + 7u]);
            if (last) {
                d_sigma += rg[rb];
                d_cp += vec3(rg[rb + 1u], rg[rb + 2u], rg[rb + 3u]);
            }
            vec3 dl = d_cp * cp * (1.0 - cp);
            acc[1] = dl.r;
            acc[2] = dl.g;
            acc[3] = dl.b;
            if (MEDIUM == 1) {
                acc[0] = d_sigma * exp(params[m]);
            } else {
                float log_sigma = 0.0;
                for (uint k = 0u; k < 8u; ++k) {
                    uint idx;
                    float w;
                    medium_corner(pc.grid, u, k, idx, w);
                    log_sigma += w * params[pc.grid_offset + idx];
                }
                float d_log = d_sigma * exp(log_sigma);
                for (uint k = 0u; k < 8u; ++k) {
                    uint idx;
                    float w;
                    medium_corner(pc.grid, u, k, idx, w);
                    if (w == 0.0) continue;
                    if (d_log != 0.0) add(pc.grid_offset + idx, w * d_log);
                    for (uint c = 0u; c < 3u; ++c) {
                        if (dl[c] != 0.0) add(pc.grid_offset + (1u + c) * plane + idx, w * dl[c]);
                    }
                }
            }
        }
        if (last) {
            for (uint c = 0u; c < 3u; ++c) {
                float bg = sigmoid(params[m + 4u + c]);
                acc[4u + c] = rg[rb + 4u + c] * bg * (1.0 - bg);
            }
        }
    }
    for (int k = 0; k < 8; ++k) part[k][lid] = acc[k];
    barrier();
    for (uint h = uint(WG) / 2u; h > 0u; h >>= 1u) {
        if (lid < h) {
            for (int k = 0; k < 8; ++k) part[k][lid] += part[k][lid + h];
        }
        barrier();
    }
    if (lid == 0u) {
        for (int k = 0; k < 8; ++k) partials[gl_WorkGroupID.x * 8u + uint(k)] = part[k][0];
    }
}
