//! An exponential moving average of a network's weights over the training steps
//! ([`crate::config::TrainConfig::ema_decay`]): validation, the saved bundle and the
//! translation calibration use the average, training goes on with the raw weights.
//!
//! The average starts at zero and is read with Adam's bias correction, `shadow / (1 -
//! decay^steps)`, so after `t` steps it is the exponentially weighted mean of the weights
//! after each of those steps (no weight from before the first step). Batch-norm running
//! statistics are averaged in the same way.

use std::path::Path;

use tch::{Tensor, nn};

use crate::NetError;

/// The running average of every variable of a `VarStore`, in name order: each variable's
/// handle (sharing its storage, so the store's updates show through) beside its sum.
pub(crate) struct WeightAverage {
    decay: f64,
    steps: u64,
    vars: Vec<(String, Tensor, Tensor)>,
}

impl WeightAverage {
    /// An empty average (no steps) of the variables of `vs`, in their layout.
    pub(crate) fn new(vs: &nn::VarStore, decay: f64) -> Self {
        let mut vars: Vec<(String, Tensor, Tensor)> = tch::no_grad(|| {
            vs.variables()
                .into_iter()
                .map(|(k, v)| {
                    let s = v.zeros_like();
                    (k, v, s)
                })
                .collect()
        });
        // A `HashMap`'s order is not fixed; the checkpoint's is.
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        Self { decay, steps: 0, vars }
    }

    /// Take the variables' values after one more optimiser step into the average.
    pub(crate) fn update(&mut self) {
        tch::no_grad(|| {
            for (_, v, s) in &mut self.vars {
                if v.is_floating_point() {
                    let _ = s.lerp_(v, 1.0 - self.decay);
                } else {
                    s.copy_(v);
                }
            }
        });
        self.steps += 1;
    }

    /// Run `f` with the averaged weights in the variables, then put the raw ones back (also
    /// when `f` fails). Without a step yet, the variables stay as they are.
    pub(crate) fn swapped_in<T>(&self, f: impl FnOnce() -> Result<T, NetError>) -> Result<T, NetError> {
        if self.steps == 0 {
            return f();
        }
        let correction = 1.0 - self.decay.powi(self.steps.min(i32::MAX as u64) as i32);
        let kept: Vec<Tensor> = tch::no_grad(|| {
            self.vars
                .iter()
                .map(|(_, v, s)| {
                    let raw = v.copy();
                    let avg =
                        if v.is_floating_point() { (s / correction).to_kind(v.kind()) } else { s.shallow_clone() };
                    v.shallow_clone().copy_(&avg);
                    raw
                })
                .collect()
        });
        let r = f();
        tch::no_grad(|| {
            for ((_, v, _), raw) in self.vars.iter().zip(&kept) {
                v.shallow_clone().copy_(raw);
            }
        });
        r
    }

    /// Write the running sums (a checkpoint).
    pub(crate) fn save(&self, path: &Path) -> Result<(), NetError> {
        let named: Vec<(&str, Tensor)> = self.vars.iter().map(|(k, _, s)| (k.as_str(), s.contiguous())).collect();
        Tensor::write_safetensors(&named, path)?;
        Ok(())
    }

    /// Read the running sums of [`WeightAverage::save`] after `steps` steps; every variable
    /// must be there with its shape.
    pub(crate) fn load(&mut self, path: &Path, steps: u64) -> Result<(), NetError> {
        let read = Tensor::read_safetensors(path).map_err(|e| NetError::file(path, e.to_string()))?;
        let read: std::collections::HashMap<String, Tensor> = read.into_iter().collect();
        tch::no_grad(|| -> Result<(), NetError> {
            for (name, _, s) in &mut self.vars {
                let r = read
                    .get(name)
                    .filter(|r| r.size() == s.size())
                    .ok_or_else(|| NetError::file(path, format!("`{name}`: missing or of another shape")))?;
                s.copy_(&r.to_kind(s.kind()).to_device(s.device()));
            }
            Ok(())
        })?;
        self.steps = steps;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn value(vs: &nn::VarStore) -> f64 {
        vs.variables()["w"].double_value(&[0])
    }

    fn set(vs: &nn::VarStore, v: f64) {
        let _ = tch::no_grad(|| vs.variables()["w"].shallow_clone().fill_(v));
    }

    /// Two steps at decay 0.5 after weights 1 and 3: the bias-corrected mean (0.5 * 1 + 3) /
    /// 1.5, in the store only inside `swapped_in`, and the same after a save and a load.
    #[test]
    fn the_average_is_the_weighted_mean_of_the_steps_and_only_swapped_in() {
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let _w = vs.root().zeros("w", &[1]);
        let mut a = WeightAverage::new(&vs, 0.5);
        assert_eq!(a.swapped_in(|| Ok(value(&vs))).unwrap(), 0.0, "no step: the raw weights");
        for v in [1.0, 3.0] {
            set(&vs, v);
            a.update();
        }
        let inside = a.swapped_in(|| Ok(value(&vs))).unwrap();
        assert!((inside - 3.5 / 1.5).abs() < 1e-6, "{inside}");
        assert_eq!(value(&vs), 3.0, "the raw weights are back");
        let failed: Result<(), NetError> = a.swapped_in(|| Err(NetError::file("x", "stop")));
        assert!(failed.is_err());
        assert_eq!(value(&vs), 3.0, "back also when the closure fails");
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("ema.safetensors");
        a.save(&p).unwrap();
        let mut b = WeightAverage::new(&vs, 0.5);
        b.load(&p, 2).unwrap();
        assert_eq!(b.swapped_in(|| Ok(value(&vs))).unwrap(), inside);
        let other = nn::VarStore::new(tch::Device::Cpu);
        let _v = other.root().zeros("v", &[1]);
        let err = WeightAverage::new(&other, 0.5).load(&p, 2).unwrap_err().to_string();
        assert!(err.contains("ema.safetensors") && err.contains("`v`"), "{err}");
    }
}
