//! A picture of the plan for people: the left image in grey, each mask
//! tinted in its own colour with its number, the Harris corner candidates
//! as red crosses, and the chosen workpiece outlined in white with the face
//! edge its angle was read from in yellow.

use image::{Rgb, RgbImage};

use super::select::Choice;
use super::Plan;
use crate::vision::corners::{Corner, GrayView};
use crate::vision::instance::{Instance, Mask};

const PALETTE: [[u8; 3]; 8] = [
    [230, 25, 75],
    [60, 180, 75],
    [0, 130, 200],
    [245, 130, 48],
    [145, 30, 180],
    [70, 240, 240],
    [240, 50, 230],
    [210, 245, 60],
];

/// 3 x 5 pixel digits, one row per 3-bit number (bit 2 is the left column).
const DIGITS: [[u8; 5]; 10] = [
    [7, 5, 5, 5, 7],
    [2, 6, 2, 2, 7],
    [7, 1, 7, 4, 7],
    [7, 1, 7, 1, 7],
    [5, 5, 7, 1, 1],
    [7, 4, 7, 1, 7],
    [7, 4, 7, 5, 7],
    [7, 1, 1, 1, 1],
    [7, 5, 7, 5, 7],
    [7, 5, 7, 1, 7],
];

/// Digit pixels are drawn this many image pixels wide.
const SCALE: i64 = 3;

fn put(img: &mut RgbImage, x: i64, y: i64, c: [u8; 3]) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, Rgb(c));
    }
}

/// Draw `n` centred on `(cx, cy)`, white on a black outline.
fn draw_number(img: &mut RgbImage, n: u32, cx: i64, cy: i64) {
    let text = n.to_string();
    let w = text.len() as i64 * 4 * SCALE - SCALE;
    let (x0, y0) = (cx - w / 2, cy - 5 * SCALE / 2);
    for (colour, grow) in [([0, 0, 0], 1), ([255, 255, 255], 0)] {
        for (i, ch) in text.bytes().enumerate() {
            let glyph = DIGITS[usize::from(ch - b'0')];
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..3 {
                    if bits & (4 >> col) == 0 {
                        continue;
                    }
                    let gx = x0 + (i as i64 * 4 + col) * SCALE;
                    let gy = y0 + row as i64 * SCALE;
                    for y in gy - grow..gy + SCALE + grow {
                        for x in gx - grow..gx + SCALE + grow {
                            put(img, x, y, colour);
                        }
                    }
                }
            }
        }
    }
}

fn outline(img: &mut RgbImage, mask: &Mask, c: [u8; 3]) {
    for (x, y) in mask.pixels() {
        let edge = x == 0
            || y == 0
            || !mask.contains(x - 1, y)
            || !mask.contains(x + 1, y)
            || !mask.contains(x, y - 1)
            || !mask.contains(x, y + 1);
        if edge {
            let (x, y) = (i64::from(x), i64::from(y));
            for (dx, dy) in [(0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)] {
                put(img, x + dx, y + dy, c);
            }
        }
    }
}

fn line(img: &mut RgbImage, a: [f32; 2], b: [f32; 2], c: [u8; 3]) {
    let steps = (b[0] - a[0]).abs().max((b[1] - a[1]).abs()).ceil().max(1.0) as i64;
    for i in 0..=steps {
        let t = i as f32 / steps as f32;
        let (x, y) = (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]));
        for d in [0, 1] {
            put(img, x.round() as i64 + d, y.round() as i64, c);
        }
    }
}

/// Render the overlay. `corners[i]` are the candidates of `instances[i]`
/// (as [`super::Planner::corners`] gives them); `plan.rows` must follow
/// `instances` in order.
pub fn render(
    image: GrayView<'_>,
    instances: &[Instance],
    plan: &Plan,
    corners: &[Vec<Corner>],
) -> RgbImage {
    let (w, h) = (image.width() as u32, image.height() as u32);
    let mut img = RgbImage::from_fn(w, h, |x, y| {
        let g = image.data()[(y * w + x) as usize];
        Rgb([g, g, g])
    });
    for (i, inst) in instances.iter().enumerate() {
        let tint = PALETTE[i % PALETTE.len()];
        for (x, y) in inst.mask.pixels() {
            if x < w && y < h {
                let p = img.get_pixel_mut(x, y);
                for (ch, t) in p.0.iter_mut().zip(tint) {
                    *ch = ((u16::from(*ch) * 3 + u16::from(t) * 2) / 5) as u8;
                }
            }
        }
    }
    if let Choice::Pick(pick) = &plan.choice {
        if let Some(inst) = instances.get(pick.row) {
            outline(&mut img, &inst.mask, [255, 255, 255]);
        }
        if let Some(Ok(angle)) = plan.rows.get(pick.row).map(|r| r.image_angle) {
            line(&mut img, angle.edge[0], angle.edge[1], [255, 230, 0]);
        }
    }
    for c in corners.iter().flatten() {
        let (x, y) = (i64::from(c.x), i64::from(c.y));
        for d in -1..=1 {
            put(&mut img, x + d, y, [255, 0, 0]);
            put(&mut img, x, y + d, [255, 0, 0]);
        }
    }
    for inst in instances {
        if let Some([cx, cy]) = inst.mask.centroid() {
            draw_number(&mut img, inst.id, cx.round() as i64, cy.round() as i64);
        }
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::tests::scene;
    use crate::plan::{PlanParams, Planner};
    use crate::vision::fuse::tests::DownCamera;
    use crate::vision::fuse::DisparityView;

    #[test]
    fn overlay_marks_masks_corners_numbers_and_the_pick() {
        let (image, disp, instances) = scene(&[
            (300.0, 300.0, 42.0, 20.0, 20.0),
            (500.0, 300.0, 40.0, 0.0, 10.0),
        ]);
        let gray = GrayView::new(1280, 1024, &image).unwrap();
        let mut planner = Planner::new(PlanParams::default()).unwrap();
        let mut plan = super::super::Plan::default();
        let view = DisparityView::new(1280, 1024, &disp).unwrap();
        planner
            .plan(gray, &view, &DownCamera::standard(), &instances, &mut plan)
            .unwrap();
        assert_eq!(plan.choice.picked(), Some(0));
        let img = render(gray, &instances, &plan, planner.corners());
        assert_eq!(img.dimensions(), (1280, 1024));
        let count = |c: [u8; 3]| img.pixels().filter(|p| p.0 == c).count();
        assert!(count([255, 0, 0]) > 10, "corner crosses");
        assert!(count([255, 255, 255]) > 100, "outline and digits");
        assert!(count([255, 230, 0]) > 10, "angle edge");
        // Far from everything the image stays grey.
        assert_eq!(img.get_pixel(1000, 900).0, [40, 40, 40]);
        // A tinted mask pixel is no longer grey.
        let p = img.get_pixel(505, 290).0;
        assert!(p[0] != p[1] || p[1] != p[2]);
        // It encodes as a PNG.
        let mut png = std::io::Cursor::new(Vec::new());
        img.write_to(&mut png, image::ImageFormat::Png).unwrap();
        assert!(png.get_ref().starts_with(b"\x89PNG"));
    }
}
