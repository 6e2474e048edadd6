#version 450
// mlp_weight_grad: weight and bias gradients of one dense layer,
//   dW[j][i] = sum_r dz[r][j] x[r][i],   db[j] = sum_r dz[r][j].
//
// Dispatch: x = ceil((OUT/4 / TJ4) * (IN4 / TI4) / WG) workgroups (one invocation per tile of
//           4 TJ4 outputs x 4 TI4 inputs of W), y = number of row chunks of ROWS_PER_CHUNK rows.
// Bindings: 0 x (rows x IN4 vec4, read), 1 dz (rows x OUT/4 vec4, read), 2 target (write).
// Specialization: 0 WG, 1 IN4, 2 OUT (multiple of 4), 3 ROWS_PER_CHUNK, 4 TJ4 (divides OUT/4),
// 5 TI4 (divides IN4).
// Why tiles larger than 4x4: on lavapipe every storage-buffer load is a per-lane scalar loop and
// they, not the multiply-adds, bound this kernel: a 16x8 tile does 128 multiply-adds per row for
// 24 loaded floats, a 4x4 one 16 for 8 (the host picks the tile, kernels/mlp_weight_grad.rs).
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
layout(constant_id = 4) const int TJ4 = 1;
layout(constant_id = 5) const int TI4 = 1;
layout(local_size_x_id = 0) in;

const int OUT4 = OUT / 4;
const int TILES_I = IN4 / TI4;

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
    if (tile >= uint((OUT4 / TJ4) * TILES_I)) return;
    uint j4 = (tile / uint(TILES_I)) * uint(TJ4);
    uint i4 = (tile % uint(TILES_I)) * uint(TI4);
    uint r0 = gl_WorkGroupID.y * uint(ROWS_PER_CHUNK);
    uint r1 = min(r0 + uint(ROWS_PER_CHUNK), pc.rows);

    // acc[(jj * 4 + c) * TI4 + ii]: output (j4 + jj) * 4 + c, inputs (i4 + ii) * 4 .. + 3.
    vec4 acc[4 * TJ4 * TI4];
    vec4 bsum[TJ4];
    for (int k = 0; k < 4 * TJ4 * TI4; ++k) acc[k] = vec4(0.0);
    for (int jj = 0; jj < TJ4; ++jj) bsum[jj] = vec4(0.0);
    for (uint r = r0; r < r1; ++r) {
        vec4 xi[TI4];
        for (int ii = 0; ii < TI4; ++ii) xi[ii] = x[r * uint(IN4) + i4 + uint(ii)];
        for (int jj = 0; jj < TJ4; ++jj) {
            vec4 g = dz[r * uint(OUT4) + j4 + uint(jj)];
            bsum[jj] += g;
            for (int c = 0; c < 4; ++c) {
                for (int ii = 0; ii < TI4; ++ii) acc[(jj * 4 + c) * TI4 + ii] += g[c] * xi[ii];
            }
        }
    }

    uint base = pc.target_offset + gl_WorkGroupID.y * pc.chunk_stride;
    uint in_w = uint(IN4 * 4);
    for (int jj = 0; jj < TJ4; ++jj) {
        for (int c = 0; c < 4; ++c) {
            uint j = (j4 + uint(jj)) * 4u + uint(c);
            for (int ii = 0; ii < TI4; ++ii) {
                vec4 a = acc[(jj * 4 + c) * TI4 + ii];
                uint i = (i4 + uint(ii)) * 4u;
                for (int k = 0; k < 4; ++k) emit(base + j * in_w + i + uint(k), a[k]);
            }
        }
    }
    if (i4 == 0u) {
        uint bbase = base + uint(OUT) * in_w + j4 * 4u;
        for (int jj = 0; jj < TJ4; ++jj) {
            for (int c = 0; c < 4; ++c) emit(bbase + uint(jj * 4 + c), bsum[jj][c]);
        }
    }
}
