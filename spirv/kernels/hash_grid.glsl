// Multiresolution hash grid lookups, mirrored by engine/src/reference/field.rs (corners).
// A level is uvec4(resolution, entries, hashed, first float in the parameter buffer).

uint vertex_index(uvec4 level, uvec3 v) {
    if (level.z != 0u) {
        return (v.x ^ (v.y * 2654435761u) ^ (v.z * 805459861u)) % level.y;
    }
    uint n = level.x + 1u;
    return v.x + v.y * n + v.z * n * n;
}

// Corner k (0..7) of the cell containing u: table float offset of feature 0, and weight.
void corner(uvec4 level, uint features, vec3 u, uint k, out uint offset, out float weight) {
    float n = float(level.x);
    vec3 s = clamp(u, 0.0, 1.0) * n;
    vec3 c = clamp(floor(s), vec3(0.0), vec3(n - 1.0));
    vec3 f = s - c;
    uvec3 b = uvec3(k & 1u, (k >> 1u) & 1u, (k >> 2u) & 1u);
    vec3 w = mix(1.0 - f, f, vec3(b));
    weight = w.x * w.y * w.z;
    offset = level.w + vertex_index(level, uvec3(c) + b) * features;
}
