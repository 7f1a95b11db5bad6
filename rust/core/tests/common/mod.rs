//! What the push fidelity tests share: distances, quantiles, and the errors of a push
//! against the same push at a finer step.

/// Euclidean distance on the table (m).
pub fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Quantile `q` of `values` (sorted in place).
pub fn quantile(values: &mut [f64], q: f64) -> f64 {
    values.sort_by(f64::total_cmp);
    values[((values.len() - 1) as f64 * q).round() as usize]
}

/// Final-position errors of every object, and of the pushed one alone (m).
#[derive(Default)]
pub struct Errors {
    /// Every object of every push.
    pub all: Vec<f64>,
    /// The pushed object of every push.
    pub pushed: Vec<f64>,
}

impl Errors {
    /// Records one push's final positions against the reference's.
    pub fn add(&mut self, out: &[[f64; 2]], reference: &[[f64; 2]], pushed: usize) {
        for (i, (a, b)) in out.iter().zip(reference).enumerate() {
            self.all.push(dist(*a, *b));
            if i == pushed {
                self.pushed.push(dist(*a, *b));
            }
        }
    }

    /// Mean error of every object (m).
    pub fn mean(&self) -> f64 {
        self.all.iter().sum::<f64>() / self.all.len() as f64
    }

    /// The distribution in mm, for the test's output: count, mean, median, p90 and max of
    /// every object, then median, p90 and max of the pushed one.
    pub fn summary(&mut self) -> String {
        let mm = |x: f64| x * 1e3;
        let mean = self.mean();
        format!(
            "{} objects: mean {:.3} mm, median {:.3}, p90 {:.3}, max {:.3}; pushed object: \
             median {:.3}, p90 {:.3}, max {:.3}",
            self.all.len(),
            mm(mean),
            mm(quantile(&mut self.all, 0.5)),
            mm(quantile(&mut self.all, 0.9)),
            mm(quantile(&mut self.all, 1.0)),
            mm(quantile(&mut self.pushed, 0.5)),
            mm(quantile(&mut self.pushed, 0.9)),
            mm(quantile(&mut self.pushed, 1.0)),
        )
    }
}
