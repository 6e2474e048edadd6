#version 450
// empty: does nothing; measures per-dispatch and per-submit overhead (benchmark only).
// Dispatch: any. No bindings. Specialization: 0 WG.
layout(constant_id = 0) const int WG = 64;
layout(local_size_x_id = 0) in;
void main() {}
