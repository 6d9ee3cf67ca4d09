//! A fixed palette of 20 distinguishable part colours (sRGB, 8 bits).

/// Colour of part n is `PART_COLOURS[n % 20]`.
pub const PART_COLOURS: [[u8; 3]; 20] = [
    [230, 25, 75],
    [60, 180, 75],
    [255, 200, 25],
    [0, 130, 200],
    [245, 130, 48],
    [145, 30, 180],
    [70, 220, 220],
    [240, 50, 230],
    [190, 230, 60],
    [250, 170, 190],
    [0, 128, 128],
    [200, 160, 255],
    [170, 110, 40],
    [255, 250, 160],
    [128, 0, 0],
    [140, 255, 195],
    [128, 128, 0],
    [255, 215, 180],
    [0, 0, 128],
    [160, 160, 160],
];

/// sRGB colour of a part label.
pub fn part_colour(label: u32) -> [u8; 3] {
    PART_COLOURS[label as usize % PART_COLOURS.len()]
}

/// Linear-light colour in [0, 1] of a part label (for shading and glTF).
pub fn part_colour_linear(label: u32) -> [f32; 3] {
    srgb8_to_linear(part_colour(label))
}

/// Linear-light colour in [0, 1] of an 8-bit sRGB colour.
pub fn srgb8_to_linear(c: [u8; 3]) -> [f32; 3] {
    c.map(|c| srgb_to_linear(c as f32 / 255.0))
}

fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colours_are_distinct() {
        for a in 0..20 {
            for b in a + 1..20 {
                let d: i32 = (0..3)
                    .map(|k| (PART_COLOURS[a][k] as i32 - PART_COLOURS[b][k] as i32).abs())
                    .sum();
                assert!(d > 40, "{a} and {b} are too close");
            }
        }
        assert_eq!(part_colour(21), PART_COLOURS[1]);
        assert!(part_colour_linear(0)[0] > 0.7 && part_colour_linear(0)[2] < 0.1);
    }
}
