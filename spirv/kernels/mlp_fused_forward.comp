#version 450
// mlp_fused_forward: the whole MLP in one dispatch (tiny-cuda-nn style): each invocation owns
// one row and keeps its activations in local arrays; each layer's weights are staged through
// shared memory in tiles of SHARED_FLOATS floats. Hidden layers use ReLU, the output ACT_OUT.
// Every layer's output is also stored to `acts` for the backward pass.
//
// Dispatch: one invocation per row, ceil(rows / WG) workgroups. No early return: all
// invocations take part in the barriers; rows past the end compute on row 0 and store nothing.
// Bindings: 0 x (rows x IN4 vec4, read), 1 acts (write), 2 params (read).
// Specialization: 0 WG, 1 IN4, 2 WIDTH4, 3 OUT, 4 HIDDEN, 5 ACT_OUT, 6 SHARED_FLOATS.
// Push: rows, capacity (rows per activation block), param_base (floats).
// On lavapipe this shape loses to the per-layer path (local arrays indexed dynamically become
// stack gathers, shared memory is plain memory); on GPUs it wins. The engine measures both.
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

layout(std430, set = 0, binding = 0) readonly buffer X { vec4 x[]; };
layout(std430, set = 0, binding = 1) writeonly buffer Acts { float acts[]; };
layout(std430, set = 0, binding = 2) readonly buffer P { float params[]; };

layout(push_constant) uniform Push {
    uint rows;
    uint capacity;
    uint param_base;
} pc;

shared vec4 sw[SHARED_FLOATS / 4];

void main() {
    uint row = gl_GlobalInvocationID.x;
    bool live = row < pc.rows;
    uint r = live ? row : 0u;

    vec4 h[MAXW4];
    vec4 o[MAXW4];
    for (int i = 0; i < MAXW4; ++i) h[i] = i < IN4 ? x[r * uint(IN4) + uint(i)] : vec4(0.0);

    for (int l = 0; l <= HIDDEN; ++l) {
        int in4 = layer_in4(l);
        int out_w = layer_out(l);
        int act = l == HIDDEN ? ACT_OUT : ACT_RELU;
        uint woff = layer_param_offset(pc.param_base, l);
        uint boff = woff + uint(out_w * in4 * 4);
        uint ablock = act_block_offset(pc.capacity, l);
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
                vec4 acc = vec4(0.0);
                for (int i = 0; i < in4; ++i) acc += sw[j * in4 + i] * h[i];
                int jj = j0 + j;
                float y = activate(act, acc.x + acc.y + acc.z + acc.w + params[boff + uint(jj)]);
                o[jj >> 2][jj & 3] = y;
                if (live) acts[ablock + row * uint(out_w) + uint(jj)] = y;
            }
        }
        for (int i = 0; i < MAXW4; ++i) h[i] = o[i];
    }
}
