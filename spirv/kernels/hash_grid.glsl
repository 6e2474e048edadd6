// Multiresolution hash grid lookups, mirrored by engine/src/reference/field.rs (corners).
// A level is uvec4(resolution, entries, hashed, first float in the parameter buffer).

uint vertex_index(uvec4 level, uvec3 v) {
    if (level.z != 0u) {
        // A hashed level has 2^log2_table entries (model::field_layout), so the reference's
        // modulo is a mask: integer division has no vector instruction on CPU drivers, and
        // lavapipe ran it lane by lane for every corner.
        return (v.x ^ (v.y * 2654435761u) ^ (v.z * 805459861u)) & (level.y - 1u);
    }
    uint n = level.x + 1u;
    return v.x + v.y * n + v.z * n * n;
}

// The cell of the level containing u: its first vertex c and u's place f in it, once per level
// for the 8 corners.
void level_cell(uvec4 level, vec3 u, out uvec3 c, out vec3 f) {
    float n = float(level.x);
    vec3 s = clamp(u, 0.0, 1.0) * n;
    vec3 cf = clamp(floor(s), vec3(0.0), vec3(n - 1.0));
    f = s - cf;
    c = uvec3(cf);
}

// Corner k (0..7) of the cell (c, f): table float offset of feature 0, and weight.
void cell_corner(uvec4 level, uint features, uvec3 c, vec3 f, uint k, out uint offset, out float weight) {
    uvec3 b = uvec3(k & 1u, (k >> 1u) & 1u, (k >> 2u) & 1u);
    vec3 w = mix(1.0 - f, f, vec3(b));
    weight = w.x * w.y * w.z;
    offset = level.w + vertex_index(level, c + b) * features;
}
