//! Thin-lens defocus of the radiance, by each sample's circle of confusion.

use super::{FrameRefs, full_screen};

pub(in crate::gpu) fn encode(enc: &mut wgpu::CommandEncoder, f: &FrameRefs) {
    if f.plan.defocus {
        full_screen(enc, "defocus", &f.targets.dof_view, &f.pipelines.defocus, &f.targets.dof_bg);
    }
}
