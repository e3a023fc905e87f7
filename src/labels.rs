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

/// Preview colors (sRGB) per label id, for colorized label images that are never read back.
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
