#version 450
// render_skip: which samples of one round of a render are evaluated, and their rows
// (empty-space skipping and early ray termination; the spec is reference::skipping). A
// render's SAMPLES samples per ray are split into rounds of consecutive samples. Before round
// k, ray r first adds the clear optical depth of round k-1's samples (their raw density, as
// render_scatter left it) to its running total; a ray whose clear transmittance has fallen
// below exp(-CLEAR_STOP_TAU) evaluates nothing more. Otherwise sample s of the round is evaluated
// when the render grid (max sigma_c over probes in the sample's cell) gives it an opacity
// sigma_max * delta of at least SKIP_ALPHA. Evaluated samples get consecutive rows (an atomic
// counter, one add per ray, so rows of a ray are contiguous and their order across rays does
// not matter: every row is computed alone), with their contracted position and the ray's
// direction copied to the row, for hash_encode and field_color_input bound to those copies.
// Skipped samples get row NONE: render_scatter gives them zero clear density, and the medium
// is still integrated over them by field_head, which needs no network.
//
// Dispatch: one invocation per ray. Bindings: 0 samples (read: delta at SAMPLE_IN * s + 1),
// 1 positions (read, contracted, 3 floats per sample), 2 dirs (read, 4 floats per ray),
// 3 grid (read, RES^3 max sigma_c over the contracted cube, x fastest), 4 slot_raw (read:
// round k-1's raw density per sample), 5 tau (read-write, the clear optical depth per ray
// before this round), 6 slot_row (write, per sample of the round), 7 row_pos (write,
// 3 floats per row), 8 row_dir (write, 4 floats per row), 9 counter (read-write: word 0 the
// round's rows so far, zeroed before the round; word 1 the chunk's, zeroed before its first
// round).
// Specialization: 0 WG, 1 SAMPLES, 2 RES. Push: rays, first (the round's first sample),
// count (its samples per ray), previous (round k-1's samples per ray; 0 in round 0).
#extension GL_GOOGLE_include_directive : require
layout(constant_id = 0) const int WG = 64;
layout(constant_id = 1) const int SAMPLES = 48;
layout(constant_id = 2) const int RES = 32;
layout(local_size_x_id = 0) in;

#include "field_head.glsl"
#include "clear_stop.glsl"

const uint SAMPLE_IN = 10u;
const uint NONE = 0xFFFFFFFFu;
// Mirrors reference::skipping: a skipped sample's opacity is below 1e-3 by the grid's bound;
// a ray stops at clear transmittance CLEAR_STOP_T (1e-3 rendered 5% faster but moved a depth by
// up to 0.9%, as the far samples' leftover weight pulls it out).
const float SKIP_ALPHA = 1e-3;

layout(std430, set = 0, binding = 0) readonly buffer Samples { float si[]; };
layout(std430, set = 0, binding = 1) readonly buffer Pos { float pos[]; };
layout(std430, set = 0, binding = 2) readonly buffer Dirs { float dirs[]; };
layout(std430, set = 0, binding = 3) readonly buffer Grid { float grid[]; };
layout(std430, set = 0, binding = 4) readonly buffer SlotRaw { float slot_raw[]; };
layout(std430, set = 0, binding = 5) buffer Tau { float tau[]; };
layout(std430, set = 0, binding = 6) writeonly buffer SlotRow { uint slot_row[]; };
layout(std430, set = 0, binding = 7) writeonly buffer RowPos { float row_pos[]; };
layout(std430, set = 0, binding = 8) writeonly buffer RowDir { float row_dir[]; };
layout(std430, set = 0, binding = 9) buffer Counter { uint rows; uint total; } counter;

layout(push_constant) uniform Push {
    uint rays;
    uint first;
    uint count;
    uint previous;
} pc;

bool evaluated(uint s) {
    vec3 q = vec3(pos[3u * s], pos[3u * s + 1u], pos[3u * s + 2u]);
    ivec3 c = clamp(ivec3(floor(q * float(RES))), ivec3(0), ivec3(RES - 1));
    float sigma = grid[(c.z * RES + c.y) * RES + c.x];
    // NaN-safe: a cell that is not a number is evaluated.
    return !(sigma * si[s * SAMPLE_IN + 1u] < SKIP_ALPHA);
}

void main() {
    uint r = gl_GlobalInvocationID.x;
    if (r >= pc.rays) return;
    uint base = r * uint(SAMPLES);
    float t = pc.previous == 0u ? 0.0 : tau[r];
    for (uint i = pc.first - pc.previous; i < pc.first; ++i) {
        float sigma = exp(min(slot_raw[base + i] + DENSITY_SHIFT, DENSITY_EXP_MAX));
        t += sigma * si[(base + i) * SAMPLE_IN + 1u];
    }
    tau[r] = t;
    bool alive = !(t > CLEAR_STOP_TAU);
    uint kept = 0u;
    for (uint i = pc.first; i < pc.first + pc.count; ++i) {
        if (alive && evaluated(base + i)) kept += 1u;
    }
    uint row = 0u;
    if (kept > 0u) {
        row = atomicAdd(counter.rows, kept);
        atomicAdd(counter.total, kept);
    }
    for (uint i = pc.first; i < pc.first + pc.count; ++i) {
        uint s = base + i;
        if (alive && evaluated(s)) {
            slot_row[s] = row;
            for (uint k = 0u; k < 3u; ++k) row_pos[3u * row + k] = pos[3u * s + k];
            for (uint k = 0u; k < 4u; ++k) row_dir[4u * row + k] = dirs[4u * r + k];
            row += 1u;
        } else {
            slot_row[s] = NONE;
        }
    }
}
