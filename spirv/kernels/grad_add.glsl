// grad_add.glsl: add(index, value) into the gradient binding GRAD_BINDING, by one of three
// means chosen at SPIR-V build time:
//   ATOMIC_FLOAT  float atomics (shaderBufferFloat32AtomicAdd);
//   ATOMIC_CAS    a compare-and-swap loop on the float's bits (core Vulkan);
//   FIXED_POINT   64-bit integer atomics on the value x 2^FIXED_SHIFT (shaderBufferInt64Atomics)
//                 into a buffer that fixed_to_float adds to the gradients after the step.
//                 Integer addition is associative, so the sum is the same in any order: the
//                 deterministic mode. A non-finite value sets the buffer's last element (the
//                 poison flag) instead, and fixed_to_float turns the gradients into NaN, which
//                 the optimiser's non-finite check skips as it would a float NaN.
// The float forms sum in whatever order the invocations run: not bit-reproducible.
#if defined(FIXED_POINT)
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#extension GL_EXT_shader_atomic_int64 : require
layout(std430, set = 0, binding = GRAD_BINDING) buffer Grads { int64_t grads[]; };
const float FIXED_SCALE = 68719476736.0; // 2^36: resolution 1.5e-11
const float FIXED_CLAMP = 1048576.0;     // 2^20 per value: the int64 holds 2^7 of them at the clamp
void add(uint index, float value) {
    if (isnan(value) || isinf(value)) {
        atomicOr(grads[grads.length() - 1], int64_t(1));
        return;
    }
    atomicAdd(grads[index], int64_t(clamp(value, -FIXED_CLAMP, FIXED_CLAMP) * FIXED_SCALE));
}
#elif defined(ATOMIC_FLOAT)
#extension GL_EXT_shader_atomic_float : require
layout(std430, set = 0, binding = GRAD_BINDING) buffer Grads { float grads[]; };
void add(uint index, float value) { atomicAdd(grads[index], value); }
#else
layout(std430, set = 0, binding = GRAD_BINDING) buffer Grads { uint grads[]; };
void add(uint index, float value) {
    uint old = grads[index];
    for (;;) {
        uint seen = atomicCompSwap(grads[index], old, floatBitsToUint(uintBitsToFloat(old) + value));
        if (seen == old) break;
        old = seen;
    }
}
#endif
