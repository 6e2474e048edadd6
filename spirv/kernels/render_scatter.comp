#version 450
// render_scatter: a render round's network outputs from the evaluated rows back to the
// samples: per sample of the round its raw density and clear colour, read from its row, or
// for a skipped sample (row NONE) a raw density of -1e30 (sigma_c = 0) and black. field_head
// then reads every sample's values from here, in sample order.
//
// Dispatch: one invocation per sample of the round (rays x count). Bindings: 0 slot_row (read),
// 1 density_out (read, rows of d_stride), 2 color_out (read, rows of c_stride), 3 slot_raw
// (write, 1 float per sample), 4 slot_rgb (write, 4 floats per sample).
// Specialization: 0 WG, 1 SAMPLES. Push: rays, first, count, d_stride, c_stride.
layout(constant_id = 0) const int WG = 64;
layout(constant_id = 1) const int SAMPLES = 48;
layout(local_size_x_id = 0) in;

const uint NONE = 0xFFFFFFFFu;

layout(std430, set = 0, binding = 0) readonly buffer SlotRow { uint slot_row[]; };
layout(std430, set = 0, binding = 1) readonly buffer DOut { float d_out[]; };
layout(std430, set = 0, binding = 2) readonly buffer COut { float c_out[]; };
layout(std430, set = 0, binding = 3) writeonly buffer SlotRaw { float slot_raw[]; };
layout(std430, set = 0, binding = 4) writeonly buffer SlotRgb { float slot_rgb[]; };

layout(push_constant) uniform Push {
    uint rays;
    uint first;
    uint count;
    uint d_stride;
    uint c_stride;
} pc;

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.rays * pc.count) return;
    uint s = (i / pc.count) * uint(SAMPLES) + pc.first + i % pc.count;
    uint row = slot_row[s];
    bool kept = row != NONE;
    slot_raw[s] = kept ? d_out[row * pc.d_stride] : -1e30;
    for (uint k = 0u; k < 3u; ++k) slot_rgb[4u * s + k] = kept ? c_out[row * pc.c_stride + k] : 0.0;
    slot_rgb[4u * s + 3u] = 0.0;
}
