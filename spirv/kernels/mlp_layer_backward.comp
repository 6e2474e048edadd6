#version 450
// mlp_layer_backward: input gradient of one dense layer, per-layer path.
//   dz = dy * act'(y)        (written in place over dy: the weight gradient needs dz)
//   dx = W^T dz              (written when WRITE_DX != 0)
//
// Dispatch: one invocation per TWO rows (each weight load feeds both), ceil(rows / (2 WG))
// workgroups in x.
// Bindings: 0 y (rows x OUT, read), 1 grad_out (rows x OUT, read dy / write dz),
//           2 dx (rows x IN4 vec4, write), 3 w (uniform: OUT x IN4 vec4).
// Specialization: 0 WG, 1 IN4, 2 OUT, 3 ACT.
// Push: rows, write_dx (0 for the first layer when no input gradient is wanted).
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(constant_id = 0) const int WG = 64;
layout(constant_id = 1) const int IN4 = 16;
layout(constant_id = 2) const int OUT = 64;
layout(constant_id = 3) const int ACT = 1;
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
    uint ra = gl_GlobalInvocationID.x * 2u;
    if (ra >= pc.rows) return;
    bool has_b = ra + 1u < pc.rows;
    uint rb = has_b ? ra + 1u : ra;
    vec4 acc_a[IN4];
    vec4 acc_b[IN4];
    for (int i = 0; i < IN4; ++i) {
        acc_a[i] = vec4(0.0);
        acc_b[i] = vec4(0.0);
    }
    for (int j = 0; j < OUT; ++j) {
        uint ka = ra * OUT + j;
        uint kb = rb * OUT + j;
        float dza = g[ka] * activate_grad_from_output(ACT, y[ka]);
        float dzb = has_b ? g[kb] * activate_grad_from_output(ACT, y[kb]) : 0.0;
        g[ka] = dza;
        if (has_b) g[kb] = dzb;
        for (int i = 0; i < IN4; ++i) {
            vec4 wv = w[j * IN4 + i];
            acc_a[i] += wv * dza;
            acc_b[i] += wv * dzb;
        }
    }
    if (pc.write_dx != 0u) {
        for (int i = 0; i < IN4; ++i) {
            dx[ra * IN4 + i] = acc_a[i];
            if (has_b) dx[rb * IN4 + i] = acc_b[i];
        }
    }
}
