//! Writes a crop of an image as PNG, enlarged: `cargo run -p racecars-altcam --example crop --
//! IN OUT.png [X Y W H [SCALE]]` (to look at a frame's car closely).

use opencv::core::{Rect, Size, Vector};
use opencv::imgcodecs;
use opencv::imgproc;
use opencv::prelude::*;

fn main() -> opencv::Result<()> {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 3 {
        eprintln!("usage: crop IN OUT.png [X Y W H [SCALE]]");
        std::process::exit(2);
    }
    let img = imgcodecs::imread(&a[1], imgcodecs::IMREAD_COLOR)?;
    let num = |i: usize, d: i32| a.get(i).and_then(|v| v.parse().ok()).unwrap_or(d);
    let rect = Rect::new(num(3, 0), num(4, 0), num(5, img.cols()), num(6, img.rows()));
    let scale = num(7, 1);
    let roi = Mat::roi(&img, rect)?;
    let mut out = Mat::default();
    imgproc::resize(
        &roi,
        &mut out,
        Size::new(rect.width * scale, rect.height * scale),
        0.0,
        0.0,
        imgproc::INTER_NEAREST,
    )?;
    imgcodecs::imwrite(&a[2], &out, &Vector::new())?;
    Ok(())
}
