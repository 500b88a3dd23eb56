//! Standard normal draws of one generator, drawn ahead in blocks of [`BLOCK`]: the same values
//! in the same order as `StandardNormal.sample(&mut rng)` one at a time, provided the generator
//! serves nothing else (the sensor noise of a digital run, MODEL.md §5). Drawn in a loop of
//! their own, the generator and the ziggurat inline into it, instead of costing a call per
//! draw inside the control update.

use rand_distr::{Distribution, StandardNormal};

use crate::random::rng::SeededRng;

/// Draws made at a time.
pub const BLOCK: usize = 64;

/// A generator's standard normal draws, in order.
#[derive(Debug)]
pub struct Normals {
    rng: SeededRng,
    block: [f64; BLOCK],
    next: usize,
}

impl Normals {
    /// The draws of `rng`, from its current state on.
    pub fn new(rng: SeededRng) -> Self {
        Self {
            rng,
            block: [0.0; BLOCK],
            next: BLOCK,
        }
    }

    /// The next draw.
    #[inline]
    pub fn draw(&mut self) -> f64 {
        if self.next == BLOCK {
            self.refill();
        }
        let z = self.block[self.next];
        self.next += 1;
        z
    }

    #[inline(never)]
    fn refill(&mut self) {
        for z in &mut self.block {
            *z = StandardNormal.sample(&mut self.rng);
        }
        self.next = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::random::rng::seeded;

    /// Across several blocks, every draw is the one drawn alone from the same generator, bit
    /// for bit.
    #[test]
    fn draws_are_those_drawn_one_at_a_time() {
        for seed in [0, 7, u64::MAX] {
            let mut alone = seeded(seed);
            let mut blocks = Normals::new(seeded(seed));
            for k in 0..5 * BLOCK + 3 {
                let z: f64 = StandardNormal.sample(&mut alone);
                assert_eq!(
                    blocks.draw().to_bits(),
                    z.to_bits(),
                    "seed {seed}, draw {k}"
                );
            }
        }
    }
}
