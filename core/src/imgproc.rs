//! Image helpers for the regressor: GRAY8 pyramids and bilinear sampling.
//!
//! The regressor samples pixel intensities at a pyramid level L (each level a 2×2 box
//! average of the one below), where features are stable. A full-resolution pixel
//! coordinate p (OpenCV convention, centres at integers) lies at `(p + 0.5) / 2^L − 0.5`
//! in level L.

/// A stack of equally sized GRAY8 views, row-major, view after view.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Views {
    pub width: usize,
    pub height: usize,
    pub count: usize,
    pub data: Vec<u8>,
}

impl Views {
    pub fn new(width: usize, height: usize, count: usize) -> Self {
        Views {
            width,
            height,
            count,
            data: vec![0; width * height * count],
        }
    }

    pub fn view(&self, c: usize) -> &[u8] {
        let n = self.width * self.height;
        &self.data[c * n..(c + 1) * n]
    }

    /// Builds level `level` of every view of a stacked full-resolution frame (`width × height`
    /// per view, `count` views) into `self`, reusing its allocation. `scratch` holds the
    /// intermediate level.
    pub fn downsample_from(
        &mut self,
        frame: &[u8],
        width: usize,
        height: usize,
        count: usize,
        level: u32,
        scratch: &mut Vec<u8>,
    ) {
        let (mut w, mut h) = (width, height);
        for _ in 0..level {
            w = (w / 2).max(1);
            h = (h / 2).max(1);
        }
        self.width = w;
        self.height = h;
        self.count = count;
        self.data.resize(w * h * count, 0);
        if level == 0 {
            self.data.copy_from_slice(&frame[..w * h * count]);
            return;
        }
        // Views in parallel, each with its own part of the scratch space.
        let (w1, h1) = ((width / 2).max(1), (height / 2).max(1));
        let part = w1 * h1 + (w1 / 2).max(1) * (h1 / 2).max(1);
        if scratch.len() < part * count {
            scratch.resize(part * count, 0);
        }
        use rayon::prelude::*;
        self.data
            .par_chunks_mut(w * h)
            .zip(frame.par_chunks(width * height))
            .zip(scratch.par_chunks_mut(part))
            .for_each(|((dst, src), scr)| pyramid_level_in(src, width, height, level, dst, scr));
    }
}

/// 2×2 box average of a GRAY8 image (odd trailing row/column dropped). Large images are
/// split by rows over the rayon pool.
pub fn half(src: &[u8], w: usize, h: usize, dst: &mut [u8]) {
    let (hw, hh) = ((w / 2).max(1), (h / 2).max(1));
    if w < 2 || h < 2 {
        dst[..hw * hh].copy_from_slice(&src[..hw * hh]);
        return;
    }
    let row = |y: usize, out: &mut [u8]| {
        let r0 = &src[2 * y * w..2 * y * w + 2 * hw];
        let r1 = &src[(2 * y + 1) * w..(2 * y + 1) * w + 2 * hw];
        for (x, o) in out.iter_mut().enumerate() {
            let s =
                r0[2 * x] as u16 + r0[2 * x + 1] as u16 + r1[2 * x] as u16 + r1[2 * x + 1] as u16;
            *o = ((s + 2) >> 2) as u8;
        }
    };
    if hw * hh >= 100_000 {
        use rayon::prelude::*;
        dst[..hw * hh]
            .par_chunks_mut(hw * 45)
            .enumerate()
            .for_each(|(k, block)| {
                for (i, out) in block.chunks_mut(hw).enumerate() {
                    row(k * 45 + i, out);
                }
            });
    } else {
        for (y, out) in dst[..hw * hh].chunks_mut(hw).enumerate() {
            row(y, out);
        }
    }
}

/// Level `level` (≥ 1) of one view into `dst`. Intermediate levels ping-pong between the two
/// parts of `scratch` (at least a half plus a quarter level in size).
fn pyramid_level_in(
    src: &[u8],
    w: usize,
    h: usize,
    level: u32,
    dst: &mut [u8],
    scratch: &mut [u8],
) {
    if level == 1 {
        half(src, w, h, dst);
        return;
    }
    let (w1, h1) = ((w / 2).max(1), (h / 2).max(1));
    let (a, b) = scratch.split_at_mut(w1 * h1);
    half(src, w, h, a);
    let (mut cw, mut ch) = (w1, h1);
    let mut in_a = true;
    for l in 1..level {
        let (nw, nh) = ((cw / 2).max(1), (ch / 2).max(1));
        let last = l + 1 == level;
        match (in_a, last) {
            (true, true) => half(&a[..cw * ch], cw, ch, dst),
            (false, true) => half(&b[..cw * ch], cw, ch, dst),
            (true, false) => half(&a[..cw * ch], cw, ch, &mut b[..nw * nh]),
            (false, false) => {
                // b → a: a is large enough for every smaller level
                let (bb, aa) = (&b[..cw * ch], &mut a[..nw * nh]);
                half(bb, cw, ch, aa)
            }
        }
        in_a = !in_a;
        cw = nw;
        ch = nh;
    }
}

/// Bilinear sample of a GRAY8 image at (x, y), clamped to the border.
#[inline(always)]
pub fn sample(img: &[u8], w: usize, h: usize, x: f32, y: f32) -> f32 {
    let x = x.max(0.0).min(w as f32 - 1.001);
    let y = y.max(0.0).min(h as f32 - 1.001);
    let (xi, yi) = (x as usize, y as usize);
    let (fx, fy) = (x - xi as f32, y - yi as f32);
    let i = yi * w + xi;
    let q = &img[i..i + w + 2];
    let (a, b, c, d) = (q[0] as f32, q[1] as f32, q[w] as f32, q[w + 1] as f32);
    let top = a + fx * (b - a);
    let bot = c + fx * (d - c);
    top + fy * (bot - top)
}

/// Full-resolution pixel coordinate → coordinate at pyramid `level`.
#[inline(always)]
pub fn to_level(p: f32, level: u32) -> f32 {
    let s = (1u32 << level) as f32;
    (p + 0.5) / s - 0.5
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pyramid_and_sampling() {
        let (w, h) = (8, 4);
        let img: Vec<u8> = (0..w * h).map(|i| ((i % w) * 10) as u8).collect();
        let mut v = Views::default();
        let mut scratch = Vec::new();
        v.downsample_from(&img, w, h, 1, 1, &mut scratch);
        assert_eq!((v.width, v.height), (4, 2));
        assert_eq!(v.data[0], 5); // (0 + 10 + 0 + 10) / 4
        v.downsample_from(&img, w, h, 1, 2, &mut scratch);
        assert_eq!((v.width, v.height), (2, 1));
        assert_eq!(v.data[0], 15);
        // deeper levels agree with repeated halving
        let (bw, bh) = (64, 32);
        let big: Vec<u8> = (0..bw * bh).map(|i| ((i * 37) % 251) as u8).collect();
        let mut chain = big.clone();
        let (mut cw, mut ch) = (bw, bh);
        for level in 1..=4u32 {
            let mut next = vec![0u8; (cw / 2) * (ch / 2)];
            half(&chain, cw, ch, &mut next);
            chain = next;
            cw /= 2;
            ch /= 2;
            v.downsample_from(&big, bw, bh, 1, level, &mut scratch);
            assert_eq!(v.data, chain, "level {level}");
        }
        // bilinear halfway between columns 1 and 2 of the original
        assert!((sample(&img, w, h, 1.5, 0.0) - 15.0).abs() < 1e-4);
        // clamped outside
        assert!((sample(&img, w, h, -5.0, -5.0) - 0.0).abs() < 1e-4);
        // level mapping: pixel centre 1.5 at level 1 is 0.5
        assert!((to_level(1.5, 1) - 0.5).abs() < 1e-6);
    }
}
