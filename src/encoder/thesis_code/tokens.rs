//! Steps 1 and 4 of the pipeline: a scaled point's token on the coarse token grid, and the
//! point a logit id stands for on the fine decode grid.

use super::ThesisCode;

/// Levels per axis of a grid of step `q` over [−1, 1]: the indices 0..=⌊2/q⌋ (the 1e-9 in
/// case 2/q rounds to just below a whole number).
fn levels(q: f64) -> usize {
    (2.0 / q + 1e-9).floor() as usize + 1
}

/// round((v + 1)/q) clamped to 0..levels; a tie goes to the even index, as with Python's
/// and numpy's `round`; NaN gives 0.
fn grid_index(v: f64, q: f64, levels: usize) -> usize {
    let r = ((v + 1.0) / q).round_ties_even();
    if r >= (levels - 1) as f64 {
        levels - 1
    } else if r > 0.0 {
        r as usize
    } else {
        0
    }
}

impl ThesisCode {
    /// Levels per axis of the token grid (27).
    pub fn token_levels(&self) -> usize {
        levels(self.token_grid)
    }

    /// Levels per axis of the decode grid (267).
    pub fn decode_levels(&self) -> usize {
        levels(self.decode_grid)
    }

    /// The token of the point (x, y): index(x)·L + index(y) on the token grid.
    pub fn token(&self, x: f64, y: f64) -> u32 {
        let l = self.token_levels();
        (grid_index(x, self.token_grid, l) * l + grid_index(y, self.token_grid, l)) as u32
    }

    /// The tokens of a scaled trajectory in block layout (2T values give T tokens).
    ///
    /// # Panics
    /// If `scaled` has an odd length.
    pub fn tokens(&self, scaled: &[f64]) -> Vec<u32> {
        assert!(
            scaled.len().is_multiple_of(2),
            "a trajectory in block layout has an even number of values (got {})",
            scaled.len()
        );
        let (xs, ys) = scaled.split_at(scaled.len() / 2);
        xs.iter().zip(ys).map(|(&x, &y)| self.token(x, y)).collect()
    }

    /// The point a logit id stands for on the decode grid: (−1 + q'·(id / L'), −1 + q'·(id % L')).
    pub fn decode_id(&self, id: u32) -> (f64, f64) {
        let l = self.decode_levels() as u32;
        (
            -1.0 + self.decode_grid * (id / l) as f64,
            -1.0 + self.decode_grid * (id % l) as f64,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::encoder::thesis_code::LOGITS;

    #[test]
    fn tokenisation_by_hand() {
        let spec = ThesisCode::default();
        assert_eq!(spec.token_levels(), 27);
        assert_eq!(spec.token(-1.0, -1.0), 0);
        assert_eq!(spec.token(1.0, 1.0), 26 * 27 + 26);
        assert_eq!(spec.token(1.0, 1.0), 728);
        // (0 + 1)/0.075 = 13.33 → 13; (−0.5 + 1)/0.075 = 6.67 → 7.
        assert_eq!(spec.token(0.0, -0.5), 13 * 27 + 7);
        // Out of range clamps; 0.96 → 26.13 → 26.
        assert_eq!(spec.token(3.0, -7.0), 26 * 27);
        assert_eq!(spec.token(0.96, f64::NAN), 26 * 27);
        // Block layout: x's first, then y's.
        assert_eq!(spec.tokens(&[-1.0, 0.0, 1.0, -0.5]), vec![26, 13 * 27 + 7]);
    }

    #[test]
    fn decoding_an_id_by_hand() {
        let spec = ThesisCode::default();
        assert_eq!(spec.decode_levels(), 267);
        let (x, y) = spec.decode_id(267 * 5 + 7);
        assert!((x - (-1.0 + 0.0375)).abs() < 1e-12, "{x}");
        assert!((y - (-1.0 + 0.0525)).abs() < 1e-12, "{y}");
        assert_eq!(spec.decode_id(0), (-1.0, -1.0));
        // The last id the 71 288 logits reach is (266, 265); (266, 266) is never decoded.
        let (x, y) = spec.decode_id(LOGITS as u32 - 1);
        assert!((x - 0.995).abs() < 1e-12 && (y - 0.9875).abs() < 1e-12);
        assert_eq!(LOGITS + 1, 267 * 267);
    }
}
