//! photopose-dataset
