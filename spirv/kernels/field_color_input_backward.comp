#version 450
// field_color_input_backward: routes the colour MLP's input gradient for the geometry
// features back to columns 1..GEO of the density MLP's output gradients (column 0 is written
// by field_head_backward) and zeroes the padding columns. The SH part has no parameters.
//
// Dispatch: one invocation per sample. Bindings: 0 color_d_input (read, rows of in_stride),
// 1 density_out_grads (write). Specialization: 0 WG, 1 GEO. Push: samples, d_stride, in_stride.
layout(constant_id = 0) const int WG = 64;
layout(constant_id = 1) const int GEO = 15;
layout(local_size_x_id = 0) in;

layout(std430, set = 0, binding = 0) readonly buffer CDIn { float c_din[]; };
layout(std430, set = 0, binding = 1) writeonly buffer DGrads { float d_grads[]; };

layout(push_constant) uniform Push {
    uint samples;
    uint d_stride;
    uint in_stride;
} pc;

void main() {
    uint s = gl_GlobalInvocationID.x;
    if (s >= pc.samples) return;
    for (int k = 0; k < GEO; ++k) d_grads[s * pc.d_stride + 1u + uint(k)] = c_din[s * pc.in_stride + uint(k)];
    for (uint k = uint(GEO) + 1u; k < pc.d_stride; ++k) d_grads[s * pc.d_stride + k] = 0.0;
}
