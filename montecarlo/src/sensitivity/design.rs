//! Saltelli's design: which inputs each of the N·(k + 2) runs takes.
//!
//! A point of a scrambled Sobol' sequence ([`super::sequence`]) in 2D coordinates gives two
//! independent points of the D uniform coordinates of the inputs: `A_j` (coordinates 0..D) and
//! `B_j` (D..2D). For each of the k factors (an input, or a group of inputs that move together)
//! the design adds `AB_j^(i)`: `A_j` with factor i's coordinates taken from `B_j` (Saltelli
//! 2002; Saltelli et al. 2010, "Variance based sensitivity analysis of model output", Comput.
//! Phys. Commun. 181, 259). Run `r = j·(k + 2) + v` is `A_j` for v = 0, `B_j` for v = 1 and
//! `AB_j^(v−2)` after, so the runs of a point are consecutive and a range of points is a range of
//! runs (what a shard runs).

use super::sequence::{MAX_DIMENSIONS, MAX_POINTS, SobolSequence};

/// One input of the analysis: a name and the uniform coordinates it moves as one.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Factor {
    /// The name in outputs (`damping`, `noise`, or a group's name).
    pub name: String,
    /// Its coordinates among the D of a point.
    pub dims: Vec<usize>,
}

/// Which matrix a run belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Matrix {
    /// The first independent point.
    A,
    /// The second.
    B,
    /// A with factor i from B.
    Ab(usize),
}

/// N points of Saltelli's design over the factors.
#[derive(Debug, Clone, PartialEq)]
pub struct Design {
    /// Base points N.
    pub points: u64,
    /// The factors; their coordinates partition 0..D.
    pub factors: Vec<Factor>,
    /// D, the uniform coordinates of a point.
    pub dims: usize,
    sequence: SobolSequence,
}

impl Design {
    /// The design of `points` base points over `factors` (which must partition `0..dims`),
    /// scrambled by `seed`; refuses what the sequence cannot give.
    pub fn new(points: u64, factors: Vec<Factor>, dims: usize, seed: u64) -> Result<Self, String> {
        if !(2..=MAX_POINTS).contains(&points) {
            return Err(format!(
                "the base sample count N must be between 2 and {MAX_POINTS} (the scrambled \
                 Sobol' sequence's length), got {points}"
            ));
        }
        if factors.is_empty() {
            return Err(
                "there is no input to vary: add [uncertainty] parameters, sensor \
                        noise or a random disturbance"
                    .into(),
            );
        }
        if 2 * dims > MAX_DIMENSIONS {
            return Err(format!(
                "at most {} uniform coordinates per point (the sequence has {MAX_DIMENSIONS} for \
                 A and B together), got {dims}",
                MAX_DIMENSIONS / 2
            ));
        }
        let mut covered: Vec<usize> = factors.iter().flat_map(|f| f.dims.clone()).collect();
        covered.sort_unstable();
        debug_assert_eq!(
            covered,
            (0..dims).collect::<Vec<_>>(),
            "factors partition D"
        );
        Ok(Self {
            points,
            factors,
            dims,
            sequence: SobolSequence::new(seed),
        })
    }

    /// k + 2: runs per base point.
    pub fn runs_per_point(&self) -> u64 {
        self.factors.len() as u64 + 2
    }

    /// N·(k + 2).
    pub fn runs(&self) -> u64 {
        self.points * self.runs_per_point()
    }

    /// The base point and matrix of run `r`.
    pub fn locate(&self, r: u64) -> (u64, Matrix) {
        let per = self.runs_per_point();
        let v = (r % per) as usize;
        let m = match v {
            0 => Matrix::A,
            1 => Matrix::B,
            _ => Matrix::Ab(v - 2),
        };
        (r / per, m)
    }

    /// The D uniforms of run `r`, each in (0, 1).
    pub fn uniforms(&self, r: u64) -> Vec<f64> {
        let (j, m) = self.locate(r);
        let a = |d: usize| self.sequence.value(j, d);
        let b = |d: usize| self.sequence.value(j, self.dims + d);
        match m {
            Matrix::A => (0..self.dims).map(a).collect(),
            Matrix::B => (0..self.dims).map(b).collect(),
            Matrix::Ab(i) => {
                let from_b = &self.factors[i].dims;
                (0..self.dims)
                    .map(|d| if from_b.contains(&d) { b(d) } else { a(d) })
                    .collect()
            }
        }
    }

    /// The name of run `r`'s matrix: `A`, `B` or `AB:<factor>`.
    pub fn matrix_name(&self, r: u64) -> String {
        match self.locate(r).1 {
            Matrix::A => "A".into(),
            Matrix::B => "B".into(),
            Matrix::Ab(i) => format!("AB:{}", self.factors[i].name),
        }
    }

    /// One output over every run, in run order, split into `f(A)`, `f(B)` and `f(AB^(i))` per
    /// factor.
    pub fn split(&self, f: &[f64]) -> Split {
        let per = self.runs_per_point() as usize;
        debug_assert_eq!(f.len() % per, 0);
        let pick = |v: usize| f.iter().skip(v).step_by(per).copied().collect::<Vec<_>>();
        Split {
            a: pick(0),
            b: pick(1),
            ab: (0..self.factors.len()).map(|i| pick(i + 2)).collect(),
        }
    }

    /// Evaluates `model` on every run's uniforms (the known-answer functions of the tests and
    /// anything cheap).
    pub fn evaluate(&self, model: impl Fn(&[f64]) -> f64) -> Vec<f64> {
        (0..self.runs()).map(|r| model(&self.uniforms(r))).collect()
    }
}

/// An output's values by matrix.
#[derive(Debug, Clone, PartialEq)]
pub struct Split {
    /// `f(A_j)`.
    pub a: Vec<f64>,
    /// `f(B_j)`.
    pub b: Vec<f64>,
    /// `f(AB_j^(i))`, per factor i.
    pub ab: Vec<Vec<f64>>,
}

/// One factor per coordinate, named `x1`, `x2`, ….
pub fn one_factor_each(dims: usize) -> Vec<Factor> {
    (0..dims)
        .map(|d| Factor {
            name: format!("x{}", d + 1),
            dims: vec![d],
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ab_runs_take_their_factor_from_b_and_the_rest_from_a() {
        let factors = vec![
            Factor {
                name: "one".into(),
                dims: vec![0],
            },
            Factor {
                name: "pair".into(),
                dims: vec![1, 2],
            },
        ];
        let d = Design::new(8, factors, 3, 1).unwrap();
        assert_eq!(d.runs(), 32);
        for j in 0..8 {
            let r = j * 4;
            let (a, b) = (d.uniforms(r), d.uniforms(r + 1));
            assert_eq!(d.locate(r + 3), (j, Matrix::Ab(1)));
            assert_eq!(d.uniforms(r + 2), vec![b[0], a[1], a[2]]);
            assert_eq!(d.uniforms(r + 3), vec![a[0], b[1], b[2]]);
            assert!(a.iter().zip(&b).all(|(x, y)| x != y));
        }
        assert_eq!(d.matrix_name(7), "AB:pair");
        let s = d.split(&(0..32).map(f64::from).collect::<Vec<_>>());
        assert_eq!(s.a[1], 4.0);
        assert_eq!(s.b[1], 5.0);
        assert_eq!(s.ab[1][1], 7.0);
        assert!(Design::new(1, one_factor_each(1), 1, 0).is_err());
        assert!(Design::new(70_000, one_factor_each(1), 1, 0).is_err());
        assert!(Design::new(8, one_factor_each(200), 200, 0).is_err());
    }
}
