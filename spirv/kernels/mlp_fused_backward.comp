#version 450
// mlp_fused_backward: backpropagation through the whole MLP in one dispatch. Per row and layer,
// from the output layer down:  dz = dy * act'(y) (stored over the layer's gradient block, the
// weight-gradient pass reads it), dy_prev = W^T dz (kept in local arrays; written to dx for the
// first layer when WRITE_DX). Weights are staged through shared memory as in the forward.
//
// Dispatch: one invocation per row, ceil(rows / WG) workgroups, no early return (barriers).
// Bindings: 0 acts (read), 1 grads (block HIDDEN holds dy on entry; every block l gets dz_l),
//           2 dx (rows x IN4 vec4, write), 3 params (read).
// Specialization: 0 WG, 1 IN4, 2 WIDTH4, 3 OUT, 4 HIDDEN, 5 ACT_OUT, 6 SHARED_FLOATS.
// Push: rows, capacity, param_base, write_dx.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(constant_id = 0) const int WG = 64;
layout(constant_id = 1) const int IN4 = 8;
layout(constant_id = 2) const int WIDTH4 = 16;
layout(constant_id = 3) const int OUT = 16;
layout(constant_id = 4) const int HIDDEN = 2;
layout(constant_id = 5) const int ACT_OUT = 0;
layout(constant_id = 6) const int SHARED_FLOATS = 4096;
layout(local_size_x_id = 0) in;

#include "mlp_layout.glsl"

// Ternaries, not max(): only simple operations are allowed on specialization constants.
const int MAXW4_A = IN4 > WIDTH4 ? IN4 : WIDTH4;
const int MAXW4 = MAXW4_A > OUT / 4 ? MAXW4_A : OUT / 4;

layout(std430, set = 0, binding = 0) readonly buffer Acts { float acts[]; };
layout(std430, set = 0, binding = 1) buffer Grads { float grads[]; };
layout(std430, set = 0, binding = 2) writeonly buffer DX { vec4 dx[]; };
layout(std430, set = 0, binding = 3) readonly buffer P { float params[]; };

layout(push_constant) uniform Push {
    uint rows;
    uint capacity;
    uint param_base;
    uint write_dx;
} pc;

shared vec4 sw[SHARED_FLOATS / 4];

void main() {
    uint row = gl_GlobalInvocationID.x;
    bool live = row < pc.rows;
    uint r = live ? row : 0u;

    vec4 g[MAXW4];
    vec4 dzv[MAXW4];
    {
        uint blk = act_block_offset(pc.capacity, HIDDEN) + r * uint(OUT);
        for (int j = 0; j < MAXW4 * 4; ++j) g[j >> 2][j & 3] = j < OUT ? grads[blk + uint(j)] : 0.0;
    }

    for (int l = HIDDEN; l >= 0; --l) {
        int in4 = layer_in4(l);
        int out_w = layer_out(l);
        int act = l == HIDDEN ? ACT_OUT : ACT_RELU;
        uint woff = layer_param_offset(pc.param_base, l);
        uint blk = act_block_offset(pc.capacity, l) + r * uint(out_w);
        for (int j = 0; j < out_w; ++j) {
            float dz = g[j >> 2][j & 3] * activate_grad_from_output(act, acts[blk + uint(j)]);
            dzv[j >> 2][j & 3] = dz;
            if (live) grads[blk + uint(j)] = dz;
        }
        if (l == 0 && pc.write_dx == 0u) break;
        for (int i = 0; i < MAXW4; ++i) g[i] = vec4(0.0);
        int tile_rows = (SHARED_FLOATS / 4) / in4;
        for (int j0 = 0; j0 < out_w; j0 += tile_rows) {
            int jn = min(tile_rows, out_w - j0);
            barrier();
            for (uint k = gl_LocalInvocationID.x; k < uint(jn * in4); k += uint(WG)) {
                uint p = woff + (uint(j0 * in4) + k) * 4u;
                sw[k] = vec4(params[p], params[p + 1u], params[p + 2u], params[p + 3u]);
            }
            barrier();
            for (int j = 0; j < jn; ++j) {
                int jj = j0 + j;
                float dz = dzv[jj >> 2][jj & 3];
                for (int i = 0; i < in4; ++i) g[i] += sw[j * in4 + i] * dz;
            }
        }
        if (l == 0 && live) {
            for (int i = 0; i < IN4; ++i) dx[row * uint(IN4) + uint(i)] = g[i];
        }
    }
}
