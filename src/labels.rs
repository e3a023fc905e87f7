//! The semantic classes of SPEC.md: id 0 is empty/unknown, 1..=11 are the classes.

/// Number of semantic classes, not counting 0 (empty / unknown).
pub const NUM_CLASSES: usize = 11;

/// Class names indexed by label id (0 = empty / unknown).
pub const NAMES: [&str; NUM_CLASSES + 1] = [
    "empty",
    "ceiling",
    "floor",
    "wall",
    "window",
    "chair",
    "bed",
    "sofa",
    "table",
    "tvs",
    "furniture",
    "objects",
];

/// Label ids, and the class channels of volumes, projected maps and logits: 0..=11.
pub const CHANNELS: usize = NUM_CLASSES + 1;

/// Preview colors (sRGB) per label id, for colorized label images that are never read back.
/// Use [`color`] / [`probs_color`] rather than indexing.
pub const PALETTE: [[u8; 3]; NUM_CLASSES + 1] = [
    [0, 0, 0],
    [153, 204, 255],
    [128, 96, 64],
    [200, 200, 200],
    [0, 200, 255],
    [255, 64, 64],
    [255, 160, 0],
    [160, 64, 255],
    [64, 200, 64],
    [255, 255, 0],
    [0, 128, 128],
    [255, 0, 200],
];

/// Label id for a class name (case-insensitive) or a number in range.
pub fn parse(s: &str) -> Option<u8> {
    let t = s.trim().to_ascii_lowercase();
    if let Ok(n) = t.parse::<u8>() {
        return (n as usize <= NUM_CLASSES).then_some(n);
    }
    NAMES.iter().position(|n| *n == t).map(|i| i as u8)
}

/// Whether `id` is a valid label id (0..=11).
pub fn is_valid(id: u8) -> bool {
    (id as usize) <= NUM_CLASSES
}

/// Preview color of a label id; an id out of range shows black, like empty.
pub fn color(id: u8) -> [u8; 3] {
    PALETTE.get(id as usize).copied().unwrap_or([0; 3])
}

/// Least non-empty probability mass for [`probs_color`] to show a class: the pixel is then
/// more likely a surface than empty (the volume-guided inpainting fills on the same rule).
pub const PREVIEW_MIN_MASS: f32 = 0.5;

/// Preview color of class probabilities (`probs[0]` = empty): the most probable non-empty
/// class where the non-empty classes hold at least [`PREVIEW_MIN_MASS`], black elsewhere.
pub fn probs_color(probs: &[f32]) -> [u8; 3] {
    let mass: f32 = probs.iter().skip(1).sum();
    let best = probs
        .iter()
        .enumerate()
        .skip(1)
        .fold(
            (0, f32::NEG_INFINITY),
            |b, (k, &x)| if x > b.1 { (k, x) } else { b },
        )
        .0;
    if mass < PREVIEW_MIN_MASS || best >= CHANNELS {
        [0; 3]
    } else {
        PALETTE[best]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn previews_agree_on_edges() {
        assert_eq!(color(3), PALETTE[3]);
        assert_eq!(color(12), [0; 3]);
        assert_eq!(color(255), [0; 3]);
        let mut p = [0f32; CHANNELS];
        p[0] = 0.6;
        p[5] = 0.4;
        assert_eq!(probs_color(&p), [0; 3]);
        p[0] = 0.3;
        p[5] = 0.5;
        p[7] = 0.2;
        assert_eq!(probs_color(&p), PALETTE[5]);
    }
}
