//! Built-in generated shapes (being written).
