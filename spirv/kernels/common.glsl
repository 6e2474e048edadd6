// Shared helpers for the scatternerf kernels. Included, never compiled alone.
//
// Activation codes are shared with engine/src/model/mlp_layout.rs (enum Activation); the
// derivative of every activation is written in terms of its OUTPUT y, so backward passes only
// need the stored layer outputs, never the pre-activations.

#define ACT_NONE 0
#define ACT_RELU 1
#define ACT_SIGMOID 2
#define ACT_EXP 3
#define ACT_SOFTPLUS 4

float activate(int act, float z) {
    if (act == ACT_RELU) return max(z, 0.0);
    if (act == ACT_SIGMOID) return 1.0 / (1.0 + exp(-z));
    if (act == ACT_EXP) return exp(z);
    // softplus, stable for large |z|: max(z,0) + log(1 + exp(-|z|))
    if (act == ACT_SOFTPLUS) return max(z, 0.0) + log(1.0 + exp(-abs(z)));
    return z;
}

// d activation / dz, expressed through y = activate(z).
float activate_grad_from_output(int act, float y) {
    if (act == ACT_RELU) return y > 0.0 ? 1.0 : 0.0;
    if (act == ACT_SIGMOID) return y * (1.0 - y);
    if (act == ACT_EXP) return y;
    if (act == ACT_SOFTPLUS) return 1.0 - exp(-y);
    return 1.0;
}
