#version 450
#extension GL_GOOGLE_include_directive : require
// field_head: turns network outputs into what render_loss composites, per sample:
//   sigma_c = exp(min(raw + DENSITY_SHIFT, 15))           (raw = density MLP output 0)
//   c_c     = colour MLP output (already sigmoid)
//   sigma_p = fog_scale * exp(log_sigma_p), c_p = sigmoid(c_p logits)     (MEDIUM 1)
//   sigma_p = fog_scale * exp(trilinear log sigma_p grid at the sample),
//   c_p = sigmoid(c_p logits + trilinear logit offsets of grid planes 1..3) (MEDIUM 2)
//   sigma_p = 0, c_p = 0                                                  (MEDIUM 0)
// and per ray (by the ray's last sample): the infinite tail holding the medium (for MEDIUM 2
// with the last sample's sigma_p), and the
// background colour sigmoid(bg logits). Mirrors reference::field::density / sigmoid.
// Parameters at medium_offset: log sigma_p, c_p logits (3), background logits (3).
//
// Dispatch: one invocation per sample. Bindings: 0 density_out (read), 1 color_out (read),
// 2 params (read), 3 samples (write fields 2..9), 4 rays (write fields 5..12),
// 5 positions (read, contracted, 3 floats per sample), 6 render_params (read: frame,
// first_ray, fog_scale).
// Specialization: 0 WG, 1 SAMPLES, 2 MEDIUM. Push: samples, d_stride, c_stride,
// medium_offset, fog_scale, grid_offset, grid, fog_from_render_params (1: the fog scale is
// the render parameters' one, so that one recorded render program serves every fog scale;
// 0: the push constant's, as training records it).
layout(constant_id = 0) const int WG = 64;
layout(constant_id = 1) const int SAMPLES = 32;
layout(constant_id = 2) const int MEDIUM = 1;
layout(local_size_x_id = 0) in;

const uint SAMPLE_IN = 10u;
const uint RAY_IN = 16u;
#include "field_head.glsl"

layout(std430, set = 0, binding = 0) readonly buffer DOut { float d_out[]; };
layout(std430, set = 0, binding = 1) readonly buffer COut { float c_out[]; };
layout(std430, set = 0, binding = 2) readonly buffer Params { float params[]; };
layout(std430, set = 0, binding = 3) writeonly buffer Samples { float si[]; };
layout(std430, set = 0, binding = 4) writeonly buffer Rays { float ri[]; };
layout(std430, set = 0, binding = 5) readonly buffer Pos { float pos[]; };
layout(std430, set = 0, binding = 6) readonly buffer RenderParams { uint frame; uint first_ray; float fog_scale; } rp;

layout(push_constant) uniform Push {
    uint samples;
    uint d_stride;
    uint c_stride;
    uint medium_offset;
    float fog_scale;
    uint grid_offset;
    uint grid;
    uint fog_from_render_params;
} pc;

float sigmoid(float x) { return 1.0 / (1.0 + exp(-x)); }

void main() {
    uint s = gl_GlobalInvocationID.x;
    if (s >= pc.samples) return;
    uint m = pc.medium_offset;
    float sigma_c = exp(min(d_out[s * pc.d_stride] + DENSITY_SHIFT, DENSITY_EXP_MAX));
    float sigma_p = 0.0;
    float fog_scale = pc.fog_from_render_params != 0u ? rp.fog_scale : pc.fog_scale;
    if (MEDIUM == 1) sigma_p = fog_scale * exp(params[m]);
    if (MEDIUM == 2) {
        vec3 u = vec3(pos[3u * s], pos[3u * s + 1u], pos[3u * s + 2u]);
        float log_sigma = 0.0;
        for (uint k = 0u; k < 8u; ++k) {
            uint idx;
            float w;
            medium_corner(pc.grid, u, k, idx, w);
            log_sigma += w * params[pc.grid_offset + idx];
        }
        sigma_p = fog_scale * exp(log_sigma);
    }
    vec3 logit = vec3(params[m + 1u], params[m + 2u], params[m + 3u]);
    if (MEDIUM == 2) {
        // c_p(x): the global airlight logits plus trilinear offsets from planes 1..3.
        vec3 u = vec3(pos[3u * s], pos[3u * s + 1u], pos[3u * s + 2u]);
        uint plane = pc.grid * pc.grid * pc.grid;
        for (uint k = 0u; k < 8u; ++k) {
            uint idx;
            float w;
            medium_corner(pc.grid, u, k, idx, w);
            for (uint c = 0u; c < 3u; ++c) logit[c] += w * params[pc.grid_offset + (1u + c) * plane + idx];
        }
    }
    vec3 c_p = MEDIUM != 0 ? vec3(sigmoid(logit.r), sigmoid(logit.g), sigmoid(logit.b)) : vec3(0.0);
    uint b = s * SAMPLE_IN;
    si[b + 2u] = sigma_c;
    for (uint c = 0u; c < 3u; ++c) si[b + 3u + c] = c_out[s * pc.c_stride + c];
    si[b + 6u] = sigma_p;
    si[b + 7u] = c_p.r;
    si[b + 8u] = c_p.g;
    si[b + 9u] = c_p.b;
    if (s % uint(SAMPLES) == uint(SAMPLES - 1)) {
        uint rb = (s / uint(SAMPLES)) * RAY_IN;
        ri[rb + 5u] = sigma_p;
        ri[rb + 6u] = uintBitsToFloat(0x7f800000u);
        ri[rb + 7u] = c_p.r;
        ri[rb + 8u] = c_p.g;
        ri[rb + 9u] = c_p.b;
        for (uint c = 0u; c < 3u; ++c) ri[rb + 10u + c] = sigmoid(params[m + 4u + c]);
    }
}
