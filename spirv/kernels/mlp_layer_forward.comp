#version 450
// mlp_layer_forward: one dense layer y = act(W x + b), per-layer path.
//
// Dispatch: one invocation per TWO rows, ceil(rows / (2 WG)) workgroups in x.
// Bindings: 0 x (rows x IN4 vec4, read), 1 y (rows x OUT floats, write),
//           2 w (uniform: OUT x IN4 vec4, row-major W[out][in]), 3 params (read, biases).
// Specialization: 0 WG, 1 IN4 (padded input width / 4), 2 OUT (padded output width), 3 ACT.
// Push: rows, bias_offset (floats into params).
// Why a uniform buffer: on lavapipe uniform loads are 8-lane gathers while storage loads are
// per-lane scalar loops, so W from a UBO measured ~3x faster (LAVAPIPE.md). The inner loop has a
// constant trip count so the input rows live in registers once the loop is unrolled. Each
// invocation computes two rows so that every weight load feeds two multiply-adds: uniform
// loads, not arithmetic, bound this kernel on lavapipe.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(constant_id = 0) const int WG = 64;
layout(constant_id = 1) const int IN4 = 16;
layout(constant_id = 2) const int OUT = 64;
layout(constant_id = 3) const int ACT = 1;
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
    uint ra = gl_GlobalInvocationID.x * 2u;
    if (ra >= pc.rows) return;
    bool has_b = ra + 1u < pc.rows;
    uint rb = has_b ? ra + 1u : ra;
    vec4 xa[IN4];
    vec4 xb[IN4];
    for (int i = 0; i < IN4; ++i) {
        xa[i] = x[ra * IN4 + i];
        xb[i] = x[rb * IN4 + i];
    }
    for (int j = 0; j < OUT; ++j) {
        vec4 acc_a = vec4(0.0);
        vec4 acc_b = vec4(0.0);
        for (int i = 0; i < IN4; ++i) {
            vec4 wv = w[j * IN4 + i];
            acc_a += wv * xa[i];
            acc_b += wv * xb[i];
        }
        float bias = params[pc.bias_offset + j];
        y[ra * OUT + j] = activate(ACT, acc_a.x + acc_a.y + acc_a.z + acc_a.w + bias);
        if (has_b) y[rb * OUT + j] = activate(ACT, acc_b.x + acc_b.y + acc_b.z + acc_b.w + bias);
    }
}
