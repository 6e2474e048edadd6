#version 450
// render_dispatch: the workgroup counts of a render round's indirect dispatches from the rows
// render_skip counted: ceil(rows / per_group[i]) workgroups for dispatch i (zero rows: zero
// workgroups), so that the encoding and the networks work on the evaluated samples alone.
//
// Dispatch: one invocation. Bindings: 0 counter (read-write: word 0 the rows; from word 4,
// DispatchIndirectCommand (x, y, z) per dispatch).
// Push: dispatches (up to 15), then the rows each dispatch's workgroup covers.
layout(local_size_x = 1) in;

layout(std430, set = 0, binding = 0) buffer Counter { uint words[]; };

layout(push_constant) uniform Push {
    uint dispatches;
    uint per_group[15];
} pc;

void main() {
    uint rows = words[0];
    for (uint i = 0u; i < min(pc.dispatches, 15u); ++i) {
        uint g = pc.per_group[i];
        words[4u + 3u * i] = (rows + g - 1u) / g;
        words[5u + 3u * i] = 1u;
        words[6u + 3u * i] = 1u;
    }
}
