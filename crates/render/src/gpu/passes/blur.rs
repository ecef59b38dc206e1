//! The optical blur in output pixels: the radiance resampled through the lens into output
//! pixels, then blurred along x (the post pass blurs along y as it reads it).

use super::{FrameRefs, post};
use crate::gpu::pipelines::PostEntry;

pub(in crate::gpu) fn encode(enc: &mut wgpu::CommandEncoder, f: &FrameRefs) {
    if !f.plan.blur {
        return;
    }
    let t = f.targets;
    post::draw(
        enc,
        f,
        "resample",
        super::super::binding::color_att(&t.out_radiance[0], wgpu::Color::TRANSPARENT),
        f.pipelines.post(PostEntry::Resample, f.plan.resample),
        post::radiance(f),
    );
    super::full_screen(enc, "blur", &t.out_radiance[1], &f.pipelines.blur, &t.blur_bg);
}
