#version 450
// mlp_layer_backward: input gradient of one dense layer, per-layer path.
//   dz = dy * act'(y)        (written in place over dy: the weight gradient needs dz)
//   dx = W^T dz              (written when WRITE_DX != 0)
//
// Dispatch: one invocation per R rows (each weight load feeds all R), ceil(rows / (R WG))
// workgroups in x.
// Bindings: 0 y (rows x OUT, read), 1 grad_out (rows x OUT, read dy / write dz),
//           2 dx (rows x IN4 vec4, write), 3 w (uniform: OUT x IN4 vec4).
// Specialization: 0 WG, 1 IN4, 2 OUT, 3 ACT, 4 R (rows per invocation,
// kernels/mlp_layer_backward.rs).
// Push: rows, write_dx (0 for the first layer when no input gradient is wanted).
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require
#include "common.glsl"

layout(constant_id = 0) const int WG = 64;
layout(constant_id = 1) const int IN4 = 16;
layout(constant_id = 2) const int OUT = 64;
layout(constant_id = 3) const int ACT = 1;
layout(constant_id = 4) const int R = 4;
layout(local_size_x_id = 0) in;

layout(std430, set = 0, binding = 0) readonly buffer Y { float y[]; };
layout(std430, set = 0, binding = 1) buffer G { float g[]; };
layout(std430, set = 0, binding = 2) writeonly buffer DX { vec4 dx[]; };
layout(std140, set = 0, binding = 3) uniform W { vec4 w[4096]; };

layout(push_constant) uniform Push {
    uint rows;
    uint write_dx;
} pc;

void main() {
    uint r0 = gl_GlobalInvocationID.x * uint(R);
    if (r0 >= pc.rows) return;
    vec4 acc[R * IN4];
    [[unroll]] for (int k = 0; k < R * IN4; ++k) acc[k] = vec4(0.0);
    for (int j = 0; j < OUT; ++j) {
        float dz[R];
        [[unroll]] for (int k = 0; k < R; ++k) {
            uint r = r0 + uint(k);
            dz[k] = 0.0;
            if (r < pc.rows) {
                uint q = r * OUT + j;
                dz[k] = g[q] * activate_grad_from_output(ACT, y[q]);
                g[q] = dz[k];
            }
        }
        [[unroll]] for (int i = 0; i < IN4; ++i) {
            vec4 wv = w[j * IN4 + i];
            [[unroll]] for (int k = 0; k < R; ++k) acc[k * IN4 + i] += wv * dz[k];
        }
    }
    if (pc.write_dx != 0u) {
        [[unroll]] for (int k = 0; k < R; ++k) {
            uint r = r0 + uint(k);
            if (r < pc.rows) {
                [[unroll]] for (int i = 0; i < IN4; ++i) dx[r * IN4 + i] = acc[k * IN4 + i];
            }
        }
    }
}
