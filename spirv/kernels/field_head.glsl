// Density parameterisation shared by field_head and field_head_backward, mirrored by
// reference::field::{DENSITY_SHIFT, DENSITY_EXP_MAX}: sigma_c = exp(min(raw + SHIFT, EXP_MAX)).
// A fresh network (raw ~ 0) starts with sigma_c = 0.018 per unit. (-8, nearly transparent,
// was tried: the fit then built surfaces slower and the fog absorbed them, sigma_p +25%.)
const float DENSITY_SHIFT = -4.0;
const float DENSITY_EXP_MAX = 15.0;

// The spatially varying medium (MEDIUM 2): log sigma_p on a GRID^3 vertex lattice over the
// contracted cube, vertex (x, y, z) at (x, y, z) / (GRID - 1), trilinear in between. Mirrors
// reference::field::medium_grid_corner.
void medium_corner(uint grid, vec3 u, uint k, out uint index, out float weight) {
    float n = float(grid - 1u);
    vec3 s = clamp(u, 0.0, 1.0) * n;
    vec3 c = clamp(floor(s), vec3(0.0), vec3(n - 1.0));
    vec3 f = s - c;
    uvec3 b = uvec3(k & 1u, (k >> 1u) & 1u, (k >> 2u) & 1u);
    vec3 w = mix(1.0 - f, f, vec3(b));
    weight = w.x * w.y * w.z;
    uvec3 v = uvec3(c) + b;
    index = v.x + v.y * grid + v.z * grid * grid;
}
