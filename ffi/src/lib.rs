//! C ABI of the scatternerf engine (see issue 4; not yet built).
