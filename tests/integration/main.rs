//! Workspace integration tests (one target, shared helpers in `common`).
