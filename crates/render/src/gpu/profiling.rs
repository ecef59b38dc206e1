//! Pass timing for profiling: the encoder is cut after each stage, submitted and waited
//! for, which serialises the frame (so only for profiling).

use super::{GpuContext, GpuError};

/// Per-stage wall times of one frame.
pub(super) struct PassTimer {
    on: bool,
    t0: std::time::Instant,
    last: f64,
    marks: Vec<(&'static str, f64)>,
}

impl PassTimer {
    pub(super) fn new(on: bool) -> Self {
        Self { on, t0: std::time::Instant::now(), last: 0.0, marks: Vec::new() }
    }

    /// Close the stage `name`: submit what `enc` holds and wait for it.
    pub(super) fn mark(
        &mut self,
        name: &'static str,
        enc: &mut wgpu::CommandEncoder,
        ctx: &GpuContext,
    ) -> Result<(), GpuError> {
        if !self.on {
            return Ok(());
        }
        let done = std::mem::replace(enc, ctx.device.create_command_encoder(&Default::default()));
        ctx.queue.submit([done.finish()]);
        ctx.wait()?;
        let now = self.t0.elapsed().as_secs_f64() * 1e3;
        self.marks.push((name, now - self.last));
        self.last = now;
        Ok(())
    }

    /// Close the last stage `name` (already submitted) once the queue is idle, and return
    /// every stage's time; `None` when timing is off.
    pub(super) fn finish(
        mut self,
        name: &'static str,
        ctx: &GpuContext,
    ) -> Result<Option<Vec<(&'static str, f64)>>, GpuError> {
        if !self.on {
            return Ok(None);
        }
        ctx.wait()?;
        self.marks.push((name, self.t0.elapsed().as_secs_f64() * 1e3 - self.last));
        Ok(Some(self.marks))
    }
}
