//! photopose-texture
