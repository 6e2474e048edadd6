#version 450
// grad_norm: first pass of the global gradient norm. Each workgroup writes
//   partials[2*wg] = sum of g^2 over its strided share, partials[2*wg+1] = count of non-finite g.
// The count is kept apart from the sum so that a huge but finite gradient (g^2 = inf in f32) is
// clipped, not mistaken for NaN.
//
// Dispatch: GROUPS workgroups (fixed: the partials buffer is sized for it), each invocation loops
// over indices gid, gid + GROUPS*WG, ...
// Bindings: 0 grads (read), 1 partials (write). Specialization: 0 WG. Push: n.
layout(constant_id = 0) const int WG = 64;
layout(local_size_x_id = 0) in;

layout(std430, set = 0, binding = 0) readonly buffer Grads { float grads[]; };
layout(std430, set = 0, binding = 1) writeonly buffer Partials { float partials[]; };

layout(push_constant) uniform Push { uint n; } pc;

shared float s_sum[WG];
shared float s_bad[WG];

void main() {
    uint stride = gl_NumWorkGroups.x * uint(WG);
    float sum = 0.0;
    float bad = 0.0;
    for (uint i = gl_GlobalInvocationID.x; i < pc.n; i += stride) {
        float g = grads[i];
        if (isnan(g) || isinf(g)) bad += 1.0; else sum += g * g;
    }
    s_sum[gl_LocalInvocationID.x] = sum;
    s_bad[gl_LocalInvocationID.x] = bad;
    barrier();
    for (uint h = uint(WG) / 2u; h > 0u; h >>= 1u) {
        if (gl_LocalInvocationID.x < h) {
            s_sum[gl_LocalInvocationID.x] += s_sum[gl_LocalInvocationID.x + h];
            s_bad[gl_LocalInvocationID.x] += s_bad[gl_LocalInvocationID.x + h];
        }
        barrier();
    }
    if (gl_LocalInvocationID.x == 0u) {
        partials[2u * gl_WorkGroupID.x] = s_sum[0];
        partials[2u * gl_WorkGroupID.x + 1u] = s_bad[0];
    }
}
