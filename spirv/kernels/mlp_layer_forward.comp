#version 450
// mlp_layer_forward: one dense layer y = act(W x + b), per-layer path.
//
// Dispatch: one invocation per R rows, ceil(rows / (R WG)) workgroups in x.
// Bindings: 0 x (rows x IN4 vec4, read), 1 y (rows x OUT floats, write),
//           2 w (uniform: OUT x IN4 vec4, row-major W[out][in]), 3 params (read, biases).
// Specialization: 0 WG, 1 IN4 (padded input width / 4), 2 OUT (padded output width), 3 ACT,
// 4 R (rows per invocation, kernels/mlp_layer_forward.rs).
// Push: rows, bias_offset (floats into params).
// Why a uniform buffer: on lavapipe uniform loads are 8-lane gathers while storage loads are
// per-lane scalar loops, so W from a UBO measured ~3x faster (LAVAPIPE.md). The inner loops have
// constant trip counts so the input rows live in registers once they are unrolled ([[unroll]]:
// without it, 128-wide layers ran 2x slower at 2 rows, their arrays indexed dynamically). Each
// invocation computes R rows so that every weight load feeds R multiply-adds: uniform loads, not
// arithmetic, bound this kernel on lavapipe.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require
#include "common.glsl"

layout(constant_id = 0) const int WG = 64;
layout(constant_id = 1) const int IN4 = 16;
layout(constant_id = 2) const int OUT = 64;
layout(constant_id = 3) const int ACT = 1;
layout(constant_id = 4) const int R = 4;
layout(local_size_x_id = 0) in;

layout(std430, set = 0, binding = 0) readonly buffer X { vec4 x[]; };
layout(std430, set = 0, binding = 1) writeonly buffer Y { float y[]; };
layout(std140, set = 0, binding = 2) uniform W { vec4 w[4096]; };
layout(std430, set = 0, binding = 3) readonly buffer P { float params[]; };

layout(push_constant) uniform Push {
    uint rows;
    uint bias_offset;
} pc;

void main() {
    uint r0 = gl_GlobalInvocationID.x * uint(R);
    if (r0 >= pc.rows) return;
    // Rows past the end repeat the last row (computed, not written).
    uint rr[R];
    [[unroll]] for (int k = 0; k < R; ++k) rr[k] = min(r0 + uint(k), pc.rows - 1u);
    vec4 xs[R * IN4];
    [[unroll]] for (int k = 0; k < R; ++k) {
        [[unroll]] for (int i = 0; i < IN4; ++i) xs[k * IN4 + i] = x[rr[k] * IN4 + i];
    }
    for (int j = 0; j < OUT; ++j) {
        vec4 acc[R];
        [[unroll]] for (int k = 0; k < R; ++k) acc[k] = vec4(0.0);
        [[unroll]] for (int i = 0; i < IN4; ++i) {
            vec4 wv = w[j * IN4 + i];
            [[unroll]] for (int k = 0; k < R; ++k) acc[k] += wv * xs[k * IN4 + i];
        }
        float bias = params[pc.bias_offset + j];
        [[unroll]] for (int k = 0; k < R; ++k) {
            if (r0 + uint(k) < pc.rows) y[rr[k] * OUT + j] = activate(ACT, acc[k].x + acc[k].y + acc[k].z + acc[k].w + bias);
        }
    }
}
