// Parameter and activation layout of one MLP, mirrored by engine/src/model/mlp_layout.rs.
// Layer l (0..=HIDDEN) maps in4(l)*4 inputs to out(l) outputs. In the flat parameter buffer its
// weights W[out][in] start at a 64-float (256-byte) aligned offset, so any layer can be bound as
// a uniform buffer on any device, and its bias follows the weights directly.
// Activation block l holds `capacity` rows of out(l) floats, blocks back to back.

int layer_in4(int l) { return l == 0 ? IN4 : WIDTH4; }
int layer_out(int l) { return l == HIDDEN ? OUT : WIDTH4 * 4; }
uint align64(uint n) { return (n + 63u) & ~63u; }

uint layer_param_offset(uint base, int l) {
    uint off = base;
    for (int k = 0; k < l; ++k) {
        uint o = uint(layer_out(k));
        off = align64(off + o * uint(layer_in4(k) * 4) + o);
    }
    return off;
}

uint act_block_offset(uint capacity, int l) {
    return uint(l) * capacity * uint(WIDTH4 * 4);
}
