//! Readers and writers of volume files (being written).
