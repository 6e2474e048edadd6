#version 450
// fixed_to_float: the deterministic mode's second pass (grad_add.glsl, FIXED_POINT):
//   grads[k] += acc[k] / 2^36, acc[k] = 0, for k < count;
// every gradient is NaN instead when the poison flag (acc's last element) is set, so that a
// non-finite contribution reaches the optimiser's non-finite check as it would with floats.
// The flag is cleared after this pass by a fill, not here (other workgroups still read it).
//
// Dispatch: one invocation per k, ceil(count / WG) workgroups.
// Bindings: 0 acc (read-write, int64: the fixed-point sums, then the poison flag),
// 1 grads (read-write). Specialization: 0 WG. Push: count.
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
layout(constant_id = 0) const int WG = 64;
layout(local_size_x_id = 0) in;

layout(std430, set = 0, binding = 0) buffer Fixed { int64_t acc[]; };
layout(std430, set = 0, binding = 1) buffer Grads { float grads[]; };

layout(push_constant) uniform Push {
    uint count;
} pc;

const float FIXED_UNIT = 1.0 / 68719476736.0; // 2^-36, as grad_add.glsl

void main() {
    uint k = gl_GlobalInvocationID.x;
    if (k >= pc.count) return;
    int64_t v = acc[k];
    acc[k] = int64_t(0);
    bool poisoned = acc[acc.length() - 1] != int64_t(0);
    grads[k] += poisoned ? uintBitsToFloat(0x7FC00000u) : float(v) * FIXED_UNIT;
}
