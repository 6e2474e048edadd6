#version 450
// reduce_partials: dst[dst_offset + k] += sum_c partials[c * count + k], k < count.
// The deterministic second pass of a chunked reduction (fixed summation order).
//
// Dispatch: one invocation per k, ceil(count / WG) workgroups.
// Bindings: 0 partials (read), 1 dst (read-write).
// Specialization: 0 WG. Push: count, chunks, dst_offset.
layout(constant_id = 0) const int WG = 64;
layout(local_size_x_id = 0) in;

layout(std430, set = 0, binding = 0) readonly buffer Partials { float partials[]; };
layout(std430, set = 0, binding = 1) buffer Dst { float dst[]; };

layout(push_constant) uniform Push {
    uint count;
    uint chunks;
    uint dst_offset;
} pc;

void main() {
    uint k = gl_GlobalInvocationID.x;
    if (k >= pc.count) return;
    float s = 0.0;
    for (uint c = 0u; c < pc.chunks; ++c) s += partials[c * pc.count + k];
    dst[pc.dst_offset + k] += s;
}
