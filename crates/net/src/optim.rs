//! The optimisers (Adam, SGD with momentum) with their state in tensors of our own, so that
//! a checkpoint holds it and a resumed run continues exactly where the interrupted one was.
//! The updates follow `torch.optim.Adam` and `torch.optim.SGD` (L2 weight decay added to the
//! gradient, no dampening, no Nesterov).

use std::path::Path;

use tch::{Tensor, nn};

use crate::NetError;
use crate::config::Optimiser;

/// An optimiser over the trainable variables of a store.
pub struct Optim {
    kind: Optimiser,
    lr: f64,
    weight_decay: f64,
    momentum: f64,
    step: i64,
    /// (name, variable, first moment or momentum buffer, second moment).
    vars: Vec<(String, Tensor, Tensor, Tensor)>,
}

const BETA1: f64 = 0.9;
const BETA2: f64 = 0.999;
const EPS: f64 = 1e-8;

impl Optim {
    /// An optimiser with zero state over `vs`'s trainable variables (sorted by name).
    pub fn new(vs: &nn::VarStore, kind: Optimiser, lr: f64, weight_decay: f64, momentum: f64) -> Self {
        let mut named: Vec<(String, Tensor)> = vs.variables().into_iter().filter(|(_, v)| v.requires_grad()).collect();
        named.sort_by(|a, b| a.0.cmp(&b.0));
        let vars = named
            .into_iter()
            .map(|(k, v)| {
                let (m, s) = tch::no_grad(|| (v.zeros_like(), v.zeros_like()));
                (k, v, m, s)
            })
            .collect();
        Self { kind, lr, weight_decay, momentum, step: 0, vars }
    }

    /// Set the learning rate of the following steps.
    pub fn set_lr(&mut self, lr: f64) {
        self.lr = lr;
    }

    /// Zero the gradients, back-propagate `loss`, update every variable.
    pub fn backward_step(&mut self, loss: &Tensor) {
        for (_, v, _, _) in &mut self.vars {
            v.zero_grad();
        }
        loss.backward();
        self.step += 1;
        let t = self.step as f64;
        tch::no_grad(|| {
            for (_, p, m, s) in &mut self.vars {
                let g = p.grad();
                if !g.defined() {
                    continue;
                }
                let g = if self.weight_decay != 0.0 { &g + &*p * self.weight_decay } else { g };
                match self.kind {
                    Optimiser::Adam => {
                        m.copy_(&(&*m * BETA1 + &g * (1.0 - BETA1)));
                        s.copy_(&(&*s * BETA2 + &g * &g * (1.0 - BETA2)));
                        let (b1, b2) = (1.0 - BETA1.powf(t), 1.0 - BETA2.powf(t));
                        let denom = s.sqrt() / b2.sqrt() + EPS;
                        p.copy_(&(&*p - &*m / denom * (self.lr / b1)));
                    }
                    Optimiser::Sgd => {
                        let d = if self.momentum != 0.0 {
                            if self.step == 1 {
                                m.copy_(&g)
                            } else {
                                m.copy_(&(&*m * self.momentum + &g))
                            }
                            m.shallow_clone()
                        } else {
                            g
                        };
                        p.copy_(&(&*p - d * self.lr));
                    }
                }
            }
        });
    }

    /// Write the state (step and moments, standard layout) to a safetensors file.
    pub fn save(&self, path: &Path) -> Result<(), NetError> {
        let mut named: Vec<(String, Tensor)> = vec![("step".into(), Tensor::from_slice(&[self.step]))];
        for (k, _, m, s) in &self.vars {
            named.push((format!("m.{k}"), m.contiguous()));
            named.push((format!("v.{k}"), s.contiguous()));
        }
        Tensor::write_safetensors(&named, path)?;
        Ok(())
    }

    /// Read the state [`Optim::save`] wrote (the same variables, names and shapes).
    pub fn load(&mut self, path: &Path) -> Result<(), NetError> {
        let bad = |m: String| NetError::file(path, m);
        let tensors: std::collections::HashMap<String, Tensor> =
            Tensor::read_safetensors(path).map_err(|e| bad(e.to_string()))?.into_iter().collect();
        let step = tensors.get("step").ok_or_else(|| bad("no `step`".into()))?;
        self.step = step.int64_value(&[0]);
        tch::no_grad(|| {
            for (k, p, m, s) in &mut self.vars {
                for (prefix, dst) in [("m", &mut *m), ("v", &mut *s)] {
                    let src = tensors.get(&format!("{prefix}.{k}")).ok_or_else(|| bad(format!("no `{prefix}.{k}`")))?;
                    if src.size() != p.size() {
                        return Err(bad(format!("`{prefix}.{k}` is {:?}, the variable {:?}", src.size(), p.size())));
                    }
                    dst.copy_(src);
                }
            }
            Ok(())
        })
    }
}
