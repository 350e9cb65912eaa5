//! The car's shape in its own frame: x forward, y left, z up, metres, origin at the centre
//! of its footprint on the track plane.

use crate::scene::CarConfig;

/// A flat polygon on the top face, with its colour.
#[derive(Debug, Clone, PartialEq)]
pub struct Decal {
    /// Corners, body frame (x forward, y left), metres.
    pub corners: Vec<[f64; 2]>,
    /// Colour, BGR.
    pub colour_bgr: [u8; 3],
}

/// A box standing on the plane (a wheel): centre, half length, half width, height.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Block {
    /// Centre, body frame, metres.
    pub centre: [f64; 2],
    /// Half length and half width, metres.
    pub half: [f64; 2],
    /// Height of the top, metres.
    pub height: f64,
}

/// The body: a prism of the rounded outline from `floor` to `roof`, wheels, decals.
#[derive(Debug, Clone, PartialEq)]
pub struct CarShape {
    /// Outline, counter-clockwise seen from above, body frame.
    pub outline: Vec<[f64; 2]>,
    /// Height of the body's underside, metres.
    pub floor: f64,
    /// Height of the top face, metres.
    pub roof: f64,
    /// Paint colour, BGR.
    pub paint_bgr: [u8; 3],
    /// Wheels.
    pub wheels: Vec<Block>,
    /// Windows and stripes, drawn on the top face in order.
    pub decals: Vec<Decal>,
}

fn arc(out: &mut Vec<[f64; 2]>, c: [f64; 2], r: f64, a0: f64, a1: f64) {
    if r <= 0.0 {
        out.push(c);
        return;
    }
    let n = 7;
    for k in 0..=n {
        let a = a0 + (a1 - a0) * k as f64 / n as f64;
        out.push([c[0] + r * a.cos(), c[1] + r * a.sin()]);
    }
}

/// The outline of a body `length` x `width` with front corners of radius `nose` and rear
/// corners of a small fixed radius.
pub fn outline(length: f64, width: f64, nose: f64) -> Vec<[f64; 2]> {
    use std::f64::consts::{FRAC_PI_2, PI};
    let (hl, hw) = (0.5 * length, 0.5 * width);
    let rear = (0.1 * width).min(hw);
    let mut o = Vec::new();
    arc(&mut o, [hl - nose, hw - nose], nose, 0.0, FRAC_PI_2);
    arc(&mut o, [-hl + rear, hw - rear], rear, FRAC_PI_2, PI);
    arc(&mut o, [-hl + rear, -hw + rear], rear, PI, 1.5 * PI);
    arc(&mut o, [hl - nose, -hw + nose], nose, 1.5 * PI, 2.0 * PI);
    o
}

const GLASS: [u8; 3] = [38, 30, 28];
const WHITE: [u8; 3] = [236, 238, 240];

impl CarShape {
    /// The race car of a scene: rounded nose, dark windscreen, side and rear windows, a white
    /// stripe over bonnet and rear deck, wheels sticking out 4 mm (at the default size).
    pub fn race_car(cfg: &CarConfig) -> Self {
        let (l, w) = (cfg.length_m, cfg.width_m);
        // Layout drawn for 0.10 x 0.05 m, scaled to the configured size.
        let p = |x: f64, y: f64| [x * l / 0.10, y * w / 0.05];
        let mut decals = vec![
            Decal {
                // windscreen, narrower toward the bonnet
                corners: vec![
                    p(0.012, -0.020),
                    p(0.028, -0.016),
                    p(0.028, 0.016),
                    p(0.012, 0.020),
                ],
                colour_bgr: GLASS,
            },
            Decal {
                // rear window
                corners: vec![
                    p(-0.036, -0.016),
                    p(-0.026, -0.019),
                    p(-0.026, 0.019),
                    p(-0.036, 0.016),
                ],
                colour_bgr: GLASS,
            },
            Decal {
                // left side window
                corners: vec![
                    p(-0.024, 0.0195),
                    p(0.010, 0.0195),
                    p(0.010, 0.0225),
                    p(-0.024, 0.0225),
                ],
                colour_bgr: GLASS,
            },
            Decal {
                // right side window
                corners: vec![
                    p(-0.024, -0.0225),
                    p(0.010, -0.0225),
                    p(0.010, -0.0195),
                    p(-0.024, -0.0195),
                ],
                colour_bgr: GLASS,
            },
        ];
        if cfg.stripe {
            let hs = 0.005;
            decals.push(Decal {
                corners: vec![p(0.030, -hs), p(0.0495, -hs), p(0.0495, hs), p(0.030, hs)],
                colour_bgr: WHITE,
            });
            decals.push(Decal {
                corners: vec![
                    p(-0.0495, -hs),
                    p(-0.038, -hs),
                    p(-0.038, hs),
                    p(-0.0495, hs),
                ],
                colour_bgr: WHITE,
            });
        }
        let wheel = |x: f64, y: f64| Block {
            centre: p(x, y),
            half: [0.008 * l / 0.10, 0.0045 * w / 0.05],
            height: 0.55 * cfg.roof_height_m,
        };
        Self {
            outline: outline(l, w, cfg.nose_radius_m),
            floor: 0.12 * cfg.roof_height_m,
            roof: cfg.roof_height_m,
            paint_bgr: cfg.colour_bgr,
            wheels: vec![
                wheel(0.031, 0.0245),
                wheel(0.031, -0.0245),
                wheel(-0.031, 0.0245),
                wheel(-0.031, -0.0245),
            ],
            decals,
        }
    }

    /// A plain block of the car's outline and colour (the still distractor): no windows,
    /// no stripe, no wheels.
    pub fn plain_block(cfg: &CarConfig) -> Self {
        Self {
            outline: outline(cfg.length_m, cfg.width_m, cfg.nose_radius_m),
            floor: 0.0,
            roof: cfg.roof_height_m,
            paint_bgr: cfg.colour_bgr,
            wheels: Vec::new(),
            decals: Vec::new(),
        }
    }
}

impl Block {
    /// Its corners, counter-clockwise, body frame.
    pub fn corners(&self) -> Vec<[f64; 2]> {
        let [cx, cy] = self.centre;
        let [hx, hy] = self.half;
        vec![
            [cx + hx, cy - hy],
            [cx + hx, cy + hy],
            [cx - hx, cy + hy],
            [cx - hx, cy - hy],
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outline_has_the_size_and_turns_left() {
        let o = outline(0.10, 0.05, 0.017);
        let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
        let mut area = 0.0;
        for (i, a) in o.iter().enumerate() {
            let b = o[(i + 1) % o.len()];
            area += a[0] * b[1] - b[0] * a[1];
            for k in 0..2 {
                lo[k] = lo[k].min(a[k]);
                hi[k] = hi[k].max(a[k]);
            }
        }
        assert!(area > 0.0);
        assert!((hi[0] - lo[0] - 0.10).abs() < 1e-9 && (hi[1] - lo[1] - 0.05).abs() < 1e-9);
        assert!((hi[0] + lo[0]).abs() < 1e-9);
    }
}
