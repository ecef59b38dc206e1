//! Colour histograms of the part (foreground) and its surroundings (background).

/// Bins per channel.
const BINS: usize = 16;

/// A pair of normalised RGB histograms with `BINS`^3 bins each.
#[derive(Debug, Clone)]
pub struct ColorModel {
    fg: Vec<f32>,
    bg: Vec<f32>,
}

fn bin(c: [f32; 3]) -> usize {
    let q = |v: f32| ((v.clamp(0.0, 255.0) as usize) * BINS / 256).min(BINS - 1);
    (q(c[0]) * BINS + q(c[1])) * BINS + q(c[2])
}

impl ColorModel {
    /// Histograms of the given foreground and background colours; `None` when either side
    /// has no samples.
    pub fn from_samples(fg: &[[f32; 3]], bg: &[[f32; 3]]) -> Option<Self> {
        if fg.is_empty() || bg.is_empty() {
            return None;
        }
        let hist = |s: &[[f32; 3]]| {
            let mut h = vec![0.0f32; BINS * BINS * BINS];
            for c in s {
                h[bin(*c)] += 1.0;
            }
            let n = s.len() as f32;
            h.iter_mut().for_each(|v| *v /= n);
            h
        };
        Some(Self { fg: hist(fg), bg: hist(bg) })
    }

    /// Blend with an earlier model: `self = rate * self + (1 - rate) * old`.
    pub fn blend(&mut self, old: &ColorModel, rate: f32) {
        for (a, b) in self.fg.iter_mut().zip(&old.fg).chain(self.bg.iter_mut().zip(&old.bg)) {
            *a = rate * *a + (1.0 - rate) * b;
        }
    }

    /// Posterior probability that a pixel of this colour is foreground (equal priors);
    /// 0.5 where neither histogram has seen the colour.
    pub fn p_fg(&self, c: [f32; 3]) -> f32 {
        let b = bin(c);
        let (f, g) = (self.fg[b], self.bg[b]);
        const EPS: f32 = 1e-6;
        (f + EPS) / (f + g + 2.0 * EPS)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn separates_two_colours_and_knows_nothing_of_a_third() {
        let m = ColorModel::from_samples(&[[200.0, 10.0, 10.0]; 50], &[[10.0, 10.0, 200.0]; 50]).unwrap();
        assert!(m.p_fg([205.0, 12.0, 8.0]) > 0.99);
        assert!(m.p_fg([12.0, 12.0, 199.0]) < 0.01);
        assert!((m.p_fg([100.0, 250.0, 100.0]) - 0.5).abs() < 1e-6);
        assert!(ColorModel::from_samples(&[], &[[0.0; 3]]).is_none());
    }
}
