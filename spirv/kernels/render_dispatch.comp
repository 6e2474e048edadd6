#version 450
// render_dispatch: the workgroup counts of a render round's indirect dispatches from the rows
// render_skip counted: ceil(rows / per_group[i]) workgroups for dispatch i (zero rows: zero
// workgroups), so that the encoding and the networks work on the evaluated samples alone.
//
// Dispatch: one invocation. Bindings: 0 counter (read-write: word 0 the rows; from word 4,
// DispatchIndirectCommand (x, y, z) per dispatch).
// Push: 16 words (as four vectors, so that the block has no array): word 0 the dispatches (up
// to 15), word 1 + i the rows a workgroup of dispatch i covers.
layout(local_size_x = 1) in;

layout(std430, set = 0, binding = 0) buffer Counter { uint words[]; };

layout(push_constant) uniform Push {
    uvec4 w0;
    uvec4 w1;
    uvec4 w2;
    uvec4 w3;
} pc;

uint word(uint k) {
    uvec4 v = k < 4u ? pc.w0 : k < 8u ? pc.w1 : k < 12u ? pc.w2 : pc.w3;
    return v[k % 4u];
}

void main() {
    uint rows = words[0];
    for (uint i = 0u; i < min(word(0u), 15u); ++i) {
        uint g = max(word(1u + i), 1u);
        words[4u + 3u * i] = (rows + g - 1u) / g;
        words[5u + 3u * i] = 1u;
        words[6u + 3u * i] = 1u;
    }
}
