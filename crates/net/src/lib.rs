//! photopose-net
