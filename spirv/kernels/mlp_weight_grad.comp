#version 450
// mlp_weight_grad: weight and bias gradients of one dense layer,
//   dW[j][i] = sum_r dz[r][j] x[r][i],   db[j] = sum_r dz[r][j].
//
// Dispatch: x = ceil(OUT/4 * IN4 / WG) workgroups (one invocation per 4x4 tile of W),
//           y = number of row chunks of ROWS_PER_CHUNK rows.
// Bindings: 0 x (rows x IN4 vec4, read), 1 dz (rows x OUT/4 vec4, read), 2 target (write).
// Specialization: 0 WG, 1 IN4, 2 OUT (multiple of 4), 3 ROWS_PER_CHUNK.
// Push: rows, target_offset (floats), chunk_stride (floats between chunks' partials).
// Reduction, chosen at SPIR-V build time (three .spv from this file):
//   default       each chunk writes its partial sums to target (a partials buffer); a second
//                 pass (reduce_partials) adds them up: deterministic, needs no atomics.
//   ATOMIC_FLOAT  atomicAdd on float into the gradient buffer (shaderBufferFloat32AtomicAdd).
//   ATOMIC_CAS    the same through a compare-and-swap loop on uint: the fallback for devices
//                 without float atomics. Both atomic forms make the sum order nondeterministic.
#extension GL_GOOGLE_include_directive : require
#ifdef ATOMIC_FLOAT
#extension GL_EXT_shader_atomic_float : require
#endif

layout(constant_id = 0) const int WG = 64;
layout(constant_id = 1) const int IN4 = 16;
layout(constant_id = 2) const int OUT = 64;
layout(constant_id = 3) const int ROWS_PER_CHUNK = 256;
layout(local_size_x_id = 0) in;

const int OUT4 = OUT / 4;

layout(std430, set = 0, binding = 0) readonly buffer X { vec4 x[]; };
layout(std430, set = 0, binding = 1) readonly buffer DZ { vec4 dz[]; };
#if defined(ATOMIC_CAS)
layout(std430, set = 0, binding = 2) buffer T { uint target[]; };
#elif defined(ATOMIC_FLOAT)
layout(std430, set = 0, binding = 2) buffer T { float target[]; };
#else
layout(std430, set = 0, binding = 2) writeonly buffer T { float target[]; };
#endif

layout(push_constant) uniform Push {
    uint rows;
    uint target_offset;
    uint chunk_stride;
} pc;

void emit(uint index, float value) {
#if defined(ATOMIC_FLOAT)
    atomicAdd(target[index], value);
#elif defined(ATOMIC_CAS)
    uint old = target[index];
    for (;;) {
        uint seen = atomicCompSwap(target[index], old, floatBitsToUint(uintBitsToFloat(old) + value));
        if (seen == old) break;
        old = seen;
    }
#else
    target[index] = value;
#endif
}

void main() {
    uint tile = gl_GlobalInvocationID.x;
    if (tile >= uint(OUT4 * IN4)) return;
    uint j4 = tile / uint(IN4);
    uint i4 = tile % uint(IN4);
    uint r0 = gl_WorkGroupID.y * uint(ROWS_PER_CHUNK);
    uint r1 = min(r0 + uint(ROWS_PER_CHUNK), pc.rows);

    vec4 a0 = vec4(0.0), a1 = vec4(0.0), a2 = vec4(0.0), a3 = vec4(0.0);
    vec4 bsum = vec4(0.0);
    for (uint r = r0; r < r1; ++r) {
        vec4 g = dz[r * uint(OUT4) + j4];
        vec4 xi = x[r * uint(IN4) + i4];
        a0 += g.x * xi;
        a1 += g.y * xi;
        a2 += g.z * xi;
        a3 += g.w * xi;
        bsum += g;
    }

    uint base = pc.target_offset + gl_WorkGroupID.y * pc.chunk_stride;
    uint in_w = uint(IN4 * 4);
    uint j = j4 * 4u;
    uint i = i4 * 4u;
    for (int c = 0; c < 4; ++c) {
        emit(base + (j + 0u) * in_w + i + uint(c), a0[c]);
        emit(base + (j + 1u) * in_w + i + uint(c), a1[c]);
        emit(base + (j + 2u) * in_w + i + uint(c), a2[c]);
        emit(base + (j + 3u) * in_w + i + uint(c), a3[c]);
    }
    if (i4 == 0u) {
        uint bbase = base + uint(OUT) * in_w + j;
        for (int c = 0; c < 4; ++c) emit(bbase + uint(c), bsum[c]);
    }
}
