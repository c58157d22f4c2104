//! Image helpers for the regressor: GRAY8 pyramids and bilinear sampling.
//!
//! The regressor samples pixel intensities at a pyramid level L (each level a 2×2 box
//! average of the one below), where features are stable, optionally smoothed there by a
//! binomial kernel and divided by their local mean ([`Sampling`]). A full-resolution pixel
//! coordinate p (OpenCV convention, centres at integers) lies at `(p + 0.5) / 2^L − 0.5`
//! in level L.

use wide::f32x8;

/// A stack of equally sized GRAY8 views, row-major, view after view.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Views {
    pub width: usize,
    pub height: usize,
    pub count: usize,
    /// What the ferns read: the views at the sampling level, smoothed and locally normalised
    /// as the [`Sampling`] says.
    pub data: Vec<u8>,
    /// The same views before local normalisation, which the appearance check reads (its
    /// relit templates model the shading that normalisation removes); empty when the
    /// sampling does not normalise, and the check then reads `data`.
    pub plain: Vec<u8>,
}

/// Which of a [`Views`]' images to read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Plane {
    /// What the ferns read ([`Views::data`]).
    Features,
    /// The views before local normalisation ([`Views::plain`]), which the appearance check
    /// reads.
    Plain,
}

/// Scratch space of [`Views::downsample_from`], reused from frame to frame.
#[derive(Clone, Debug, Default)]
pub struct PyramidScratch {
    /// The intermediate pyramid levels and the smoothing's horizontal pass.
    levels: Vec<u8>,
    /// The local normalisation's, one per view.
    norm: Vec<NormScratch>,
}

impl Views {
    pub fn new(width: usize, height: usize, count: usize) -> Self {
        Views {
            width,
            height,
            count,
            data: vec![0; width * height * count],
            plain: Vec::new(),
        }
    }

    /// View `c` as the ferns read it.
    pub fn view(&self, c: usize) -> &[u8] {
        let n = self.width * self.height;
        &self.data[c * n..(c + 1) * n]
    }

    /// View `c` of `plane`: [`Plane::Plain`] is [`Self::plain`], or [`Self::view`] when the
    /// views are not normalised.
    pub fn plane(&self, c: usize, plane: Plane) -> &[u8] {
        let n = self.width * self.height;
        match plane {
            Plane::Plain if self.plain.len() >= (c + 1) * n => &self.plain[c * n..(c + 1) * n],
            _ => self.view(c),
        }
    }

    /// Builds every view of a stacked full-resolution frame (`width × height` per view,
    /// `count` views) at `sampling`'s level, smoothed and locally normalised as it says, into
    /// `self` (the normalised views in `data`, the views before normalisation in `plain`),
    /// reusing its allocations and `scratch`'s.
    pub fn downsample_from(
        &mut self,
        frame: &[u8],
        width: usize,
        height: usize,
        count: usize,
        sampling: Sampling,
        scratch: &mut PyramidScratch,
    ) {
        let level = sampling.level;
        let (mut w, mut h) = (width, height);
        for _ in 0..level {
            w = (w / 2).max(1);
            h = (h / 2).max(1);
        }
        self.width = w;
        self.height = h;
        self.count = count;
        self.data.resize(w * h * count, 0);
        let norm = sampling.local_norm as usize;
        if norm > 0 {
            self.plain.resize(w * h * count, 0);
        } else {
            self.plain.clear();
        }
        // Views in parallel, each with its own part of the scratch space: the pyramid's
        // intermediate levels, then the smoothing's horizontal pass (a level-sized part).
        let (w1, h1) = ((width / 2).max(1), (height / 2).max(1));
        let part = if level == 0 {
            w * h
        } else {
            w1 * h1 + (w1 / 2).max(1) * (h1 / 2).max(1)
        };
        if scratch.levels.len() < part * count {
            scratch.levels.resize(part * count, 0);
        }
        if scratch.norm.len() < count {
            scratch.norm.resize_with(count, NormScratch::default);
        }
        use rayon::prelude::*;
        let radius = sampling.smoothing;
        let one =
            |dst: &mut [u8], src: &[u8], scr: &mut [u8], ns: &mut NormScratch, plain: &mut [u8]| {
                if level == 0 {
                    dst.copy_from_slice(&src[..w * h]);
                } else {
                    pyramid_level_in(src, width, height, level, dst, scr);
                }
                if radius > 0 {
                    binomial_smooth(dst, &mut scr[..w * h], w, h, radius);
                }
                if norm > 0 {
                    plain.copy_from_slice(dst);
                    local_normalise(plain, dst, w, h, norm, ns);
                }
            };
        let views = self
            .data
            .par_chunks_mut(w * h)
            .zip(frame.par_chunks(width * height))
            .zip(scratch.levels.par_chunks_mut(part))
            .zip(scratch.norm.par_iter_mut());
        if norm > 0 {
            views
                .zip(self.plain.par_chunks_mut(w * h))
                .for_each(|((((dst, src), scr), ns), plain)| one(dst, src, scr, ns, plain));
        } else {
            views.for_each(|(((dst, src), scr), ns)| one(dst, src, scr, ns, &mut []));
        }
    }
}

/// The least local mean [`local_normalise`] divides by, DN: darker neighbourhoods (a
/// shadow, the background) are divided by this instead, so that their noise is not
/// amplified without bound.
pub const LOCAL_NORM_MIN_MEAN: f32 = 8.0;

/// The value [`local_normalise`] maps a pixel equal to its local mean to.
pub const LOCAL_NORM_UNIT: f32 = 128.0;

/// The side, in pixels, of the blocks over which [`local_normalise`] takes its local means;
/// its radius is a whole number of blocks.
pub const LOCAL_NORM_BLOCK: usize = 4;

/// Scratch space of [`local_normalise`], reused from frame to frame.
#[derive(Clone, Debug, Default)]
pub struct NormScratch {
    /// Column sums of one block row.
    acc: Vec<u16>,
    /// Pixel sums per block.
    sums: Vec<u32>,
    /// Per block column: the pixel width of its box.
    widths: Vec<f32>,
    /// The current block row's box sums down each block column, their prefix sums, and the
    /// box sums.
    column: Vec<u32>,
    prefix: Vec<u32>,
    boxes: Vec<f32>,
    /// The gain (unit / local mean, in 1/256) per block, then per block row upsampled to
    /// the full width.
    gain: Vec<u16>,
    up: Vec<u16>,
}

/// Fractional bits of [`local_normalise`]'s gains.
const GAIN_BITS: u32 = 8;

/// Local normalisation of one GRAY8 view (`w × h`): each pixel of `src` divided by its local
/// mean, scaled so that a pixel equal to its mean reads [`LOCAL_NORM_UNIT`], rounded and
/// clamped to 8 bits, into `dst`. A gain of the whole view, and shading that varies little
/// across the neighbourhood, cancel; texture and edges finer than it remain, as contrast.
///
/// The local mean: the view is cut into blocks of [`LOCAL_NORM_BLOCK`]² pixels (the last
/// row and column of blocks may be partial); each block's is the mean of the pixels of the
/// blocks within `r / LOCAL_NORM_BLOCK` blocks of it in each direction that lie in the view
/// (a box of side 2r + 4 pixels, cut at the borders). The gains, unit / mean,
/// are interpolated bilinearly between block centres (clamped beyond the outer ones) and
/// multiply the pixels. `r` is a multiple of the block side ([`TrainSettings::validate`]
/// refuses others; here it is rounded down).
///
/// The division is done once per block; the gains are fixed-point (1/256), so the per-pixel
/// work is an integer blend and multiply in loops that vectorise. Against exact arithmetic
/// an output is at most 2 steps off.
///
/// [`TrainSettings::validate`]: crate::regress::TrainSettings::validate
pub fn local_normalise(
    src: &[u8],
    dst: &mut [u8],
    w: usize,
    h: usize,
    r: usize,
    s: &mut NormScratch,
) {
    if w == 0 || h == 0 {
        return;
    }
    let b = LOCAL_NORM_BLOCK;
    let (src, dst) = (&src[..w * h], &mut dst[..w * h]);
    let (cw, ch) = (w.div_ceil(b), h.div_ceil(b));
    let k = r / b;
    // block sums
    s.acc.resize(w, 0);
    s.sums.resize(cw * ch, 0);
    let whole = w / b;
    for yc in 0..ch {
        let (y0, y1) = (yc * b, (yc * b + b).min(h));
        s.acc.fill(0);
        for row in src[y0 * w..y1 * w].chunks_exact(w) {
            for (a, &v) in s.acc.iter_mut().zip(row) {
                *a += v as u16;
            }
        }
        let sums = &mut s.sums[yc * cw..(yc + 1) * cw];
        for (m, c) in sums.iter_mut().zip(s.acc.chunks_exact(b)) {
            *m = c.iter().map(|&a| a as u32).sum();
        }
        // the last block of a row can be narrower
        if whole < cw {
            sums[whole] = s.acc[whole * b..].iter().map(|&a| a as u32).sum();
        }
    }
    // The box around each block: blocks [c − k, c + k] inside the view. Its pixel count
    // factorises into a width and a height (only the last block of a row or column is
    // partial).
    let extent = |c: usize, n: usize| (c.saturating_sub(k), (c + k + 1).min(n));
    let pixels = |from: usize, to: usize, size: usize| (to * b).min(size) - from * b;
    s.widths.clear();
    s.widths.extend((0..cw).map(|xc| {
        let (xa, xb) = extent(xc, cw);
        pixels(xa, xb, w) as f32
    }));
    // Sums over the box: the rows' sums slide down the view (vectorised across it), then
    // each row's sums over columns come from its prefix sums. Integers throughout: exact.
    s.column.clear();
    s.column.resize(cw, 0);
    for yr in 0..k.min(ch) {
        for (c, &v) in s.column.iter_mut().zip(&s.sums[yr * cw..(yr + 1) * cw]) {
            *c += v;
        }
    }
    s.prefix.resize(cw + 1, 0);
    s.boxes.resize(cw, 0.0);
    let scale = LOCAL_NORM_UNIT * (1 << GAIN_BITS) as f32;
    s.gain.resize(cw * ch, 0);
    for yc in 0..ch {
        if yc + k < ch {
            let add = &s.sums[(yc + k) * cw..(yc + k + 1) * cw];
            for (c, &v) in s.column.iter_mut().zip(add) {
                *c += v;
            }
        }
        if yc > k {
            let sub = &s.sums[(yc - k - 1) * cw..(yc - k) * cw];
            for (c, &v) in s.column.iter_mut().zip(sub) {
                *c -= v;
            }
        }
        let mut run = 0u32;
        for (p, &c) in s.prefix[1..].iter_mut().zip(&s.column) {
            run += c;
            *p = run;
        }
        // the box sums along the row: the interior's columns at a fixed offset (vectorised),
        // the k at each end cut at the border
        let boxes = &mut s.boxes[..cw];
        // interior columns [k, cw − k), when there are any
        let (lo, hi) = if cw > 2 * k { (k, cw - k) } else { (cw, cw) };
        for xc in (0..lo).chain(hi..cw) {
            let (xa, xb) = extent(xc, cw);
            boxes[xc] = (s.prefix[xb] - s.prefix[xa]) as f32;
        }
        if lo < hi {
            let (tops, bottoms) = (&s.prefix[lo + k + 1..=hi + k], &s.prefix[lo - k..hi - k]);
            for ((o, &top), &bottom) in boxes[lo..hi].iter_mut().zip(tops).zip(bottoms) {
                *o = (top - bottom) as f32;
            }
        }
        // gains, unit / mean in 1/256 (at most unit / min mean = 16: 4096), eight at a time
        let (ya, yb) = extent(yc, ch);
        let height = f32x8::splat(pixels(ya, yb, h) as f32);
        let (scale8, floor8) = (f32x8::splat(scale), f32x8::splat(LOCAL_NORM_MIN_MEAN));
        let gains = &mut s.gain[yc * cw..(yc + 1) * cw];
        for ((g, bx), wd) in gains
            .chunks_mut(8)
            .zip(boxes.chunks(8))
            .zip(s.widths.chunks(8))
        {
            let load =
                |v: &[f32]| f32x8::from(std::array::from_fn(|i| v.get(i).copied().unwrap_or(1.0)));
            let mean = load(bx) / (load(wd) * height);
            let q = (scale8 / mean.max(floor8)).round_int().to_array();
            for (o, q) in g.iter_mut().zip(q) {
                *o = q as u16;
            }
        }
    }
    // Bilinear weights in eighths: pixel p lies at block coordinate (p + ½)/b − ½, so pixels
    // 4i + 2 … 4i + 5 lie between the centres of blocks i and i + 1, at 1/8, 3/8, 5/8 and
    // 7/8 of the way; those before the first centre and after the last take the end blocks.
    let tap = |p: usize, n: usize| -> (usize, usize, u16) {
        let f8 = (2 * p + 1).saturating_sub(b) as isize; // 8 × block coordinate, ≥ 0
        let i = ((f8 / 8) as usize).min(n - 1);
        let t8 = if i + 1 < n {
            (f8 - 8 * i as isize) as u16
        } else {
            0
        };
        (i, (i + 1).min(n - 1), t8)
    };
    const EIGHTHS: [u16; LOCAL_NORM_BLOCK] = [1, 3, 5, 7];
    const _: () = assert!(LOCAL_NORM_BLOCK == 4, "the taps above are for blocks of 4");
    // every block row upsampled to the full width
    s.up.resize(ch * w, 0);
    for yc in 0..ch {
        let gr = &s.gain[yc * cw..(yc + 1) * cw];
        let up = &mut s.up[yc * w..(yc + 1) * w];
        let half = b / 2;
        up[..half.min(w)].fill(gr[0]);
        let mut x = half;
        let mut i = 0;
        // four intervals (16 pixels) at a time: block i + q/4 against the one after it
        {
            use wide::u16x16;
            let (t16, u16_) = (
                u16x16::new(std::array::from_fn(|q| EIGHTHS[q % 4])),
                u16x16::new(std::array::from_fn(|q| 8 - EIGHTHS[q % 4])),
            );
            let four = u16x16::splat(4);
            while i + 4 < cw && x + 4 * b <= w {
                let Ok(g) = <&[u16; 5]>::try_from(&gr[i..i + 5]) else {
                    break;
                };
                let a = u16x16::new(std::array::from_fn(|q| g[q / 4]));
                let c = u16x16::new(std::array::from_fn(|q| g[q / 4 + 1]));
                let o = (a * u16_ + c * t16 + four) >> 3;
                up[x..x + 4 * b].copy_from_slice(bytemuck::cast_slice(&[o]));
                x += 4 * b;
                i += 4;
            }
        }
        // the rest, pixel by pixel (at most four intervals, then the last block)
        for (xi, o) in up.iter_mut().enumerate().skip(x) {
            let (i, j, t) = tap(xi, cw);
            *o = (gr[i] * (8 - t) + gr[j] * t + 4) >> 3;
        }
    }
    // per row: the blend of the two block rows around it, times the pixels
    for y in 0..h {
        let (i, j, t) = tap(y, ch);
        let (ua, ub) = (&s.up[i * w..(i + 1) * w], &s.up[j * w..(j + 1) * w]);
        let (v, out) = (&src[y * w..(y + 1) * w], &mut dst[y * w..(y + 1) * w]);
        apply_gains(v, ua, ub, t, out);
    }
}

/// One row of [`local_normalise`]'s output: `out = round(v · g / 256)`, clamped to 255, where
/// g blends the gain rows `ua` and `ub` as `(ua · (8 − t) + ub · t + 4) >> 3`. Sixteen
/// pixels at a time in 16-bit lanes: g ≤ [`MAX_GAIN`] and the blend is at most 8 · that
/// (fits u16); the product is `mul_scale_round((v << 7), g)`, that is
/// `(v · 128 · g + 2^14) >> 15`, the same rounding as `(v · g + 128) >> 8`, and v · 128 <
/// 2^15 and g < 2^15 keep it in i16.
fn apply_gains(v: &[u8], ua: &[u16], ub: &[u16], t: u16, out: &mut [u8]) {
    use wide::{i16x8, i16x16, u8x16, u16x16};
    let (ta, tb) = (8 - t, t);
    let n = out.len() / 16 * 16;
    let (ta16, tb16, four) = (u16x16::splat(ta), u16x16::splat(tb), u16x16::splat(4));
    for (((o, p), a), c) in out[..n]
        .chunks_exact_mut(16)
        .zip(v.chunks_exact(16))
        .zip(ua.chunks_exact(16))
        .zip(ub.chunks_exact(16))
    {
        let load = |x: &[u16]| bytemuck::pod_read_unaligned::<u16x16>(bytemuck::cast_slice(x));
        let g = (load(a) * ta16 + load(c) * tb16 + four) >> 3;
        let px: i16x16 = i16x16::from(bytemuck::pod_read_unaligned::<u8x16>(p)) << 7i32;
        let q = px.mul_scale_round(bytemuck::cast::<u16x16, i16x16>(g));
        let [lo, hi]: [i16x8; 2] = bytemuck::cast(q);
        o.copy_from_slice(bytemuck::bytes_of(&u8x16::narrow_i16x8(lo, hi)));
    }
    for (((o, &p), &a), &c) in out[n..].iter_mut().zip(&v[n..]).zip(&ua[n..]).zip(&ub[n..]) {
        let g = (a * ta + c * tb + 4) >> 3;
        let q = (p as u32 * g as u32 + (1 << (GAIN_BITS - 1))) >> GAIN_BITS;
        *o = q.min(255) as u8;
    }
}

/// The largest gain [`local_normalise`] applies, in 1/256: unit / min mean.
const MAX_GAIN: u32 = (LOCAL_NORM_UNIT as u32) * (1 << GAIN_BITS) / LOCAL_NORM_MIN_MEAN as u32;
const _: () = assert!(
    8 * MAX_GAIN <= u16::MAX as u32,
    "blended gains must fit u16"
);

/// Where the regressor reads intensities: a pyramid level, smoothed there by a binomial
/// kernel of radius `smoothing` (0: none; 1, 2, 3: the 3-, 5- and 7-tap binomials, σ = 0.71,
/// 1.0 and 1.22 level pixels, in both directions), then divided by its local mean over a
/// box of radius `local_norm` level pixels (0: not normalised; [`local_normalise`]).
/// Smoothing makes the features' response to sub-pixel motion smooth, and blunts blur, noise
/// and compression, at the cost of detail; local normalisation removes the shading a change
/// of light brings, at the cost of the coarse intensity structure. The model stores both, so
/// training and tracking read the same images.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Sampling {
    pub level: u32,
    pub smoothing: u32,
    pub local_norm: u32,
}

impl Sampling {
    /// The largest smoothing radius.
    pub const MAX_SMOOTHING: u32 = 3;
    /// The largest local normalisation radius, level pixels.
    pub const MAX_LOCAL_NORM: u32 = 64;

    /// A level without smoothing or normalisation.
    pub const fn level(level: u32) -> Self {
        Sampling {
            level,
            smoothing: 0,
            local_norm: 0,
        }
    }
}

/// Separable binomial smoothing of one GRAY8 view (`w × h`) in place, by
/// [`Sampling::smoothing`]'s kernel of `radius` (1 to 3; larger radii use 3), borders
/// clamped. `tmp` (`w · h` bytes) holds the horizontal pass, rounded to 8 bits, which the
/// vertical pass reads back into `view`. The taps are constants and the inner loops run over
/// fixed blocks of 64 pixels, so both passes vectorise.
pub fn binomial_smooth(view: &mut [u8], tmp: &mut [u8], w: usize, h: usize, radius: u32) {
    match radius {
        0 => {}
        1 => smooth_with(view, tmp, w, h, &[1, 2, 1]),
        2 => smooth_with(view, tmp, w, h, &[1, 4, 6, 4, 1]),
        _ => smooth_with(view, tmp, w, h, &[1, 6, 15, 20, 15, 6, 1]),
    }
}

/// Pixels per block of the smoothing's inner loops.
const BLOCK: usize = 64;

fn smooth_with<const N: usize>(view: &mut [u8], tmp: &mut [u8], w: usize, h: usize, k: &[u16; N]) {
    let r = N / 2;
    // the taps sum to 2^(2r): 255 · 2^(2r) plus the rounding term fits u16 for r ≤ 3
    let shift = 2 * r as u32;
    let round = 1u16 << (shift - 1);
    let (view, tmp) = (&mut view[..w * h], &mut tmp[..w * h]);
    let clamped = |src: &[u8], x: usize| -> u8 {
        let mut acc = round;
        for (t, &c) in k.iter().enumerate() {
            acc += c * src[(x + t).saturating_sub(r).min(w - 1)] as u16;
        }
        (acc >> shift) as u8
    };
    // horizontal, row by row: the r pixels at each border clamped, the interior in blocks,
    // the last block overlapping the one before it so that no interior pixel is left to
    // the clamped path (views narrower than a block plus both borders take it throughout)
    for (src, dst) in view.chunks_exact(w).zip(tmp.chunks_exact_mut(w)) {
        if w < BLOCK + 2 * r {
            for (x, o) in dst.iter_mut().enumerate() {
                *o = clamped(src, x);
            }
            continue;
        }
        for x in (0..r).chain(w - r..w) {
            dst[x] = clamped(src, x);
        }
        // output x reads src[x − r … x + r]: in dst[r..], tap t is src[t..]
        let n = w - 2 * r;
        let taps: [&[u8]; N] = std::array::from_fn(|t| &src[t..t + n]);
        blocked_row(k, round, shift, taps, &mut dst[r..w - r]);
    }
    // vertical: output row y from rows y − r … y + r (clamped), in blocks across the row
    // (rows narrower than a block pixel by pixel)
    for y in 0..h {
        let rows: [usize; N] = std::array::from_fn(|t| (y + t).saturating_sub(r).min(h - 1) * w);
        let out = &mut view[y * w..(y + 1) * w];
        if w < BLOCK {
            for (xi, o) in out.iter_mut().enumerate() {
                let mut acc = round;
                for (t, &c) in k.iter().enumerate() {
                    acc += c * tmp[rows[t] + xi] as u16;
                }
                *o = (acc >> shift) as u8;
            }
            continue;
        }
        let taps: [&[u8]; N] = std::array::from_fn(|t| &tmp[rows[t]..rows[t] + w]);
        blocked_row(k, round, shift, taps, out);
    }
}

/// One row of a separable pass: `out[x] = (round + Σ_t k[t] · taps[t][x]) >> shift` for
/// every x, in fixed blocks of [`BLOCK`] pixels with constant taps (so the inner loops
/// vectorise), the last block overlapping the one before it so that no pixel is left over.
/// `out` is at least a block long, and every tap at least as long as `out`.
#[inline(always)]
fn blocked_row<const N: usize>(
    k: &[u16; N],
    round: u16,
    shift: u32,
    taps: [&[u8]; N],
    out: &mut [u8],
) {
    let last = out.len() - BLOCK;
    let mut x = 0;
    loop {
        let mut acc = [round; BLOCK];
        for (&c, tap) in k.iter().zip(&taps) {
            let s: &[u8; BLOCK] = tap[x..x + BLOCK].try_into().unwrap();
            for i in 0..BLOCK {
                acc[i] += c * s[i] as u16;
            }
        }
        for (o, a) in out[x..x + BLOCK].iter_mut().zip(acc) {
            *o = (a >> shift) as u8;
        }
        if x == last {
            break;
        }
        x = (x + BLOCK).min(last);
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

/// How sampled intensities become feature values.
///
/// `Linear` is the paper's: the 8-bit value itself, so a feature is a difference of
/// intensities and moves with every change of gain, exposure or illumination. `Log` is
/// [`LOG_SCALE`]·ln(v + [`LOG_OFFSET`]): a feature is then a log ratio of two nearby
/// points' intensities, unchanged by a gain that multiplies both (exposure, the camera's
/// gain, the strength of a light, and to first order a change of light that reaches both
/// points alike). `Normalized` standardises each view: v' = [`NORM_SCALE`]·(v − μ)/σ, μ and σ
/// the mean and standard deviation of the view (at the sampled pyramid level) over a grid of
/// every [`NORM_STRIDE`]th pixel, so a feature is unchanged by a gain and an offset of that
/// camera (exposure, gain, black level, flare), camera by camera. Sampling stays bilinear in
/// the 8-bit image; the value is mapped after.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Intensity {
    Linear,
    Log,
    Normalized,
}

/// `Normalized`: feature units per standard deviation of the view (an 8-bit difference of
/// about one σ of a typical face view is 50 levels, so thresholds stay in familiar units).
pub const NORM_SCALE: f32 = 50.0;
/// `Normalized`: the grid step, in pixels of the sampled level, of the view statistics.
pub const NORM_STRIDE: usize = 4;

/// The affine map `(mul, add)` of `intensity` for one view (`img`, `w × h`, GRAY8): a
/// sampled value v becomes `mul · map(v) + add`. `(1, 0)` but for `Normalized`, whose σ is
/// floored at one 8-bit level (a flat view is not amplified into noise).
pub fn view_affine(intensity: Intensity, img: &[u8], w: usize, h: usize) -> (f32, f32) {
    if intensity != Intensity::Normalized || w == 0 || h == 0 {
        return (1.0, 0.0);
    }
    let (mut sum, mut sum2, mut n) = (0u64, 0u64, 0u64);
    for row in img.chunks_exact(w).take(h).step_by(NORM_STRIDE) {
        for &v in row.iter().step_by(NORM_STRIDE) {
            sum += v as u64;
            sum2 += (v as u64) * (v as u64);
            n += 1;
        }
    }
    if n == 0 {
        return (1.0, 0.0);
    }
    let mean = sum as f64 / n as f64;
    let var = (sum2 as f64 / n as f64 - mean * mean).max(0.0);
    let mul = NORM_SCALE as f64 / var.sqrt().max(1.0);
    (mul as f32, (-mean * mul) as f32)
}

/// `Log` intensities: LOG_SCALE · ln(v + LOG_OFFSET), v the 8-bit value.
pub const LOG_SCALE: f32 = 40.0;
/// Keeps dark pixels (noise-dominated) from swinging the log, in 8-bit steps.
pub const LOG_OFFSET: f32 = 8.0;
/// Entries per 8-bit step of the log table.
const LOG_STEPS: f32 = 16.0;

/// The log table: entry i holds the `Log` value of i / 16 (0 ≤ v ≤ 255.9375).
pub fn log_table() -> &'static [f32] {
    static TABLE: std::sync::OnceLock<Vec<f32>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        (0..=(256.0 * LOG_STEPS) as usize)
            .map(|i| LOG_SCALE * (i as f32 / LOG_STEPS + LOG_OFFSET).ln())
            .collect()
    })
}

impl Intensity {
    /// The feature value of a sampled 8-bit intensity `v` (in [0, 255]).
    #[inline(always)]
    pub fn map(self, v: f32) -> f32 {
        match self {
            Intensity::Linear | Intensity::Normalized => v,
            Intensity::Log => log_table()[log_index(v)],
        }
    }
}

/// Index of `v` in [`log_table`].
#[inline(always)]
pub fn log_index(v: f32) -> usize {
    ((v * LOG_STEPS) as usize).min((256.0 * LOG_STEPS) as usize)
}

impl std::fmt::Display for Intensity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Intensity::Linear => "linear",
            Intensity::Log => "log",
            Intensity::Normalized => "normalized",
        })
    }
}

impl std::str::FromStr for Intensity {
    type Err = crate::Error;
    fn from_str(s: &str) -> crate::Result<Self> {
        match s {
            "linear" => Ok(Intensity::Linear),
            "log" => Ok(Intensity::Log),
            "normalized" | "normalised" => Ok(Intensity::Normalized),
            _ => Err(crate::Error::invalid(
                "intensity",
                format!("{s:?}: expected linear, log or normalized"),
            )),
        }
    }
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
    fn log_features_ignore_a_common_gain() {
        // two nearby points, then both under a gain of 1.6 (about two thirds of a stop): the
        // log feature moves by 3 % (the offset's share), the linear one by 60 %
        let (a, b, g) = (120.0f32, 80.0f32, 1.6f32);
        let d0 = Intensity::Log.map(a) - Intensity::Log.map(b);
        let d1 = Intensity::Log.map(g * a) - Intensity::Log.map(g * b);
        assert!((d1 / d0 - 1.0).abs() < 0.05, "{d0} {d1}");
        // linear differences scale with the gain
        let l0 = a - b;
        let l1 = g * a - g * b;
        assert!((l1 / l0 - g).abs() < 1e-6);
        assert_eq!(Intensity::Linear.map(37.5), 37.5);
        assert!(Intensity::Log.map(300.0).is_finite() && Intensity::Log.map(-5.0).is_finite());
    }

    #[test]
    fn normalized_features_ignore_a_global_gain_and_offset() {
        // a view with structure, then the same view under gain 0.6 and offset +40 (values
        // stay within 8 bits): every feature (a difference of two mapped samples) is unchanged
        // up to the 8-bit rounding, while the linear one moves by the gain
        let (w, h) = (64, 48);
        let img: Vec<u8> = (0..w * h)
            .map(|i| (60.0 + 50.0 * ((i % w) as f32 * 0.3).sin() + (i / w) as f32) as u8)
            .collect();
        let other: Vec<u8> = img
            .iter()
            .map(|&v| (0.6 * v as f32 + 40.0).round() as u8)
            .collect();
        let (m0, a0) = view_affine(Intensity::Normalized, &img, w, h);
        let (m1, a1) = view_affine(Intensity::Normalized, &other, w, h);
        let feature = |im: &[u8], m: f32, a: f32, p: (usize, usize), q: (usize, usize)| {
            let v =
                |(x, y): (usize, usize)| m * Intensity::Normalized.map(im[y * w + x] as f32) + a;
            v(p) - v(q)
        };
        let pairs = [((3, 4), (20, 30)), ((10, 10), (11, 10)), ((40, 2), (5, 45))];
        for (p, q) in pairs {
            let f0 = feature(&img, m0, a0, p, q);
            let f1 = feature(&other, m1, a1, p, q);
            assert!(
                (f1 - f0).abs() < 0.02 * NORM_SCALE,
                "{p:?}-{q:?}: {f0} vs {f1}"
            );
            // a single sample is standardised too: gain and offset both gone
            let s0 = m0 * img[p.1 * w + p.0] as f32 + a0;
            let s1 = m1 * other[p.1 * w + p.0] as f32 + a1;
            assert!((s1 - s0).abs() < 0.02 * NORM_SCALE, "{s0} vs {s1}");
        }
        let (l0, l1) = (
            img[4 * w + 3] as f32 - img[30 * w + 20] as f32,
            other[4 * w + 3] as f32 - other[30 * w + 20] as f32,
        );
        assert!((l1 / l0 - 0.6).abs() < 0.05, "linear {l0} {l1}");
        // linear and log views are not rescaled; a flat view is not amplified
        assert_eq!(view_affine(Intensity::Linear, &img, w, h), (1.0, 0.0));
        assert_eq!(view_affine(Intensity::Log, &img, w, h), (1.0, 0.0));
        let flat = vec![128u8; w * h];
        let (m, a) = view_affine(Intensity::Normalized, &flat, w, h);
        assert_eq!(m, NORM_SCALE);
        assert!((m * 128.0 + a).abs() < 1e-3);
        assert_eq!(
            "normalized".parse::<Intensity>().unwrap(),
            Intensity::Normalized
        );
    }

    /// The binomial smoothing written plainly: every tap clamped, each pass rounded.
    fn smooth_reference(img: &[u8], w: usize, h: usize, radius: u32) -> Vec<u8> {
        let taps: Vec<u32> = match radius {
            1 => vec![1, 2, 1],
            2 => vec![1, 4, 6, 4, 1],
            _ => vec![1, 6, 15, 20, 15, 6, 1],
        };
        let r = taps.len() / 2;
        let shift = 2 * r as u32;
        let pass = |src: &[u8], dx: usize, dy: usize| -> Vec<u8> {
            let mut out = vec![0u8; w * h];
            for y in 0..h {
                for x in 0..w {
                    let mut s = 1u32 << (shift - 1);
                    for (k, t) in taps.iter().enumerate() {
                        let xx = (x + k * dx).saturating_sub(r * dx).min(w - 1);
                        let yy = (y + k * dy).saturating_sub(r * dy).min(h - 1);
                        s += t * src[yy * w + xx] as u32;
                    }
                    out[y * w + x] = (s >> shift) as u8;
                }
            }
            out
        };
        pass(&pass(img, 1, 0), 0, 1)
    }

    #[test]
    fn binomial_smoothing_is_the_binomial_kernel() {
        // an impulse spreads into the outer product of the binomial taps
        let (w, h) = (9, 9);
        let mut img = vec![0u8; w * h];
        img[4 * w + 4] = 255;
        let mut tmp = vec![0u8; w * h];
        let mut v = img.clone();
        binomial_smooth(&mut v, &mut tmp, w, h, 1);
        // [1 2 1]/4 ⊗ [1 2 1]/4 of 255, each pass rounded: 64, 128, 64 then 16, 32, 64…
        assert_eq!(v[4 * w + 4], 64);
        assert_eq!(v[4 * w + 3], 32);
        assert_eq!(v[3 * w + 3], 16);
        assert_eq!(v[4 * w + 6], 0);
        // a flat view is unchanged at every radius, and radius 0 changes nothing
        for radius in 0..=3 {
            let mut flat = vec![97u8; 70 * 5];
            binomial_smooth(&mut flat, &mut vec![0; 70 * 5], 70, 5, radius);
            assert!(flat.iter().all(|&p| p == 97), "radius {radius}");
        }
        // the blocked, vectorisable passes equal the plain clamped definition, on widths
        // that are not a multiple of the block, widths where the last block overlaps its
        // neighbour by one pixel or by all but one (a block plus both borders, ± 1), and
        // views thinner than the kernel
        let sizes = [
            (150usize, 37usize),
            (64, 2),
            (3, 70),
            (1, 1),
            (63, 9),
            (65, 9),
        ];
        let edges = (64..=71).chain([127, 128, 129, 200, 640]).map(|w| (w, 7));
        for (w, h) in sizes.into_iter().chain(edges) {
            let img: Vec<u8> = (0..w * h)
                .map(|i| ((i * 7919 + i / w * 13) % 256) as u8)
                .collect();
            for radius in 1..=3 {
                let mut v = img.clone();
                binomial_smooth(&mut v, &mut vec![0; w * h], w, h, radius);
                assert_eq!(v, smooth_reference(&img, w, h, radius), "{w}×{h} r{radius}");
            }
        }
        // its spread is the kernel's: σ² = r/2 per axis, measured on an impulse at radius 3
        let (w, h) = (31, 31);
        let mut imp = vec![0u8; w * h];
        imp[15 * w + 15] = 255;
        binomial_smooth(&mut imp, &mut vec![0; w * h], w, h, 3);
        let (mut m, mut v2) = (0.0f64, 0.0f64);
        for y in 0..h {
            for x in 0..w {
                let p = imp[y * w + x] as f64;
                m += p;
                v2 += p * ((x as f64 - 15.0).powi(2));
            }
        }
        let sigma2 = v2 / m;
        assert!((sigma2 - 1.5).abs() < 0.15, "σ² {sigma2}");
    }

    #[test]
    fn smoothed_sampling_smooths_the_level() {
        let (w, h) = (64, 32);
        let img: Vec<u8> = (0..w * h).map(|i| ((i * 37) % 251) as u8).collect();
        let (mut plain, mut smooth) = (Views::default(), Views::default());
        let mut scratch = PyramidScratch::default();
        plain.downsample_from(&img, w, h, 1, Sampling::level(1), &mut scratch);
        let sampling = Sampling {
            level: 1,
            smoothing: 2,
            local_norm: 0,
        };
        // two stacked copies of img: each view is smoothed on its own
        let img2: Vec<u8> = img.iter().chain(img.iter()).copied().collect();
        smooth.downsample_from(&img2, w, h, 2, sampling, &mut scratch);
        assert_eq!((smooth.width, smooth.height, smooth.count), (32, 16, 2));
        let expect = smooth_reference(&plain.data[..32 * 16], 32, 16, 2);
        assert_eq!(smooth.view(0), &expect[..]);
        assert_eq!(smooth.view(1), &expect[..]);
        // level 0 smooths the frame itself
        let mut full = Views::default();
        full.downsample_from(
            &img,
            w,
            h,
            1,
            Sampling {
                level: 0,
                smoothing: 1,
                local_norm: 0,
            },
            &mut scratch,
        );
        assert_eq!(full.data, smooth_reference(&img, w, h, 1));
    }

    /// The plain definition of [`local_normalise`], in f64: the mean of the pixels of the
    /// blocks within r / 4 inside the view, its reciprocal interpolated between block
    /// centres.
    fn local_normalise_reference(img: &[u8], w: usize, h: usize, r: usize) -> Vec<u8> {
        let b = LOCAL_NORM_BLOCK;
        let (cw, ch, k) = (w.div_ceil(b), h.div_ceil(b), (r / b) as isize);
        // the mean of the pixels of the blocks within k of block (xc, yc)
        let recip = |xc: usize, yc: usize| {
            let (mut sum, mut n) = (0.0, 0.0);
            let (xa, ya) = (
                (xc as isize - k).max(0) as usize,
                (yc as isize - k).max(0) as usize,
            );
            let (xb, yb) = ((xc + k as usize + 1).min(cw), (yc + k as usize + 1).min(ch));
            for y in ya * b..(yb * b).min(h) {
                for x in xa * b..(xb * b).min(w) {
                    sum += img[y * w + x] as f64;
                    n += 1.0;
                }
            }
            LOCAL_NORM_UNIT as f64 / (sum / n).max(LOCAL_NORM_MIN_MEAN as f64)
        };
        let tap = |p: usize, n: usize| {
            let f = ((p as f64 + 0.5) / b as f64 - 0.5).max(0.0);
            let i = (f as usize).min(n - 1);
            (i, (i + 1).min(n - 1), f - i as f64)
        };
        let mut out = vec![0u8; w * h];
        for y in 0..h {
            let (y0, y1, ty) = tap(y, ch);
            for x in 0..w {
                let (x0, x1, tx) = tap(x, cw);
                let top = recip(x0, y0) * (1.0 - tx) + recip(x1, y0) * tx;
                let bottom = recip(x0, y1) * (1.0 - tx) + recip(x1, y1) * tx;
                let g = top * (1.0 - ty) + bottom * ty;
                out[y * w + x] = (img[y * w + x] as f64 * g).round().min(255.0) as u8;
            }
        }
        out
    }

    #[test]
    fn local_normalisation_divides_by_the_local_mean() {
        // the blocked, vectorised form equals the plain definition, on views whose size is
        // not a multiple of the block, and smaller than the neighbourhood or one block
        let mut ns = NormScratch::default();
        for (w, h, r) in [
            (40usize, 23usize, 8usize),
            // rows with 16-pixel runs and tails of each length class
            (131, 29, 12),
            (640, 40, 16),
            (17, 9, 16),
            (5, 3, 4),
            (1, 1, 4),
            (64, 36, 0),
        ] {
            let img: Vec<u8> = (0..w * h)
                .map(|i| (20 + (i * 7919 + i / w * 31) % 200) as u8)
                .collect();
            let mut out = vec![0u8; w * h];
            local_normalise(&img, &mut out, w, h, r, &mut ns);
            let expect = local_normalise_reference(&img, w, h, r);
            // fixed-point gains against f64: at most two steps apart
            for (i, (&a, &b)) in out.iter().zip(&expect).enumerate() {
                assert!(a.abs_diff(b) <= 2, "{w}×{h} r{r} at {i}: {a} against {b}");
            }
        }
        // a flat view reads the unit, whatever its level (above the floor)
        let (w, h) = (30, 20);
        for level in [20u8, 90, 250] {
            let mut out = vec![0u8; w * h];
            local_normalise(&vec![level; w * h], &mut out, w, h, 4, &mut ns);
            assert!(
                out.iter().all(|&v| v == LOCAL_NORM_UNIT as u8),
                "level {level}"
            );
        }
        // texture under a gain and under a smooth shading ramp reads nearly as it does
        // unshaded: the shading cancels where it varies little across the neighbourhood
        let (w, h) = (96, 64);
        let tex: Vec<f32> = (0..w * h)
            .map(|i| 100.0 + 30.0 * (((i * 7919) % 97) as f32 / 96.0 - 0.5))
            .collect();
        let mut norm = |shade: &dyn Fn(usize) -> f32| {
            let img: Vec<u8> = (0..w * h)
                .map(|i| (tex[i] * shade(i)).round().clamp(0.0, 255.0) as u8)
                .collect();
            let mut out = vec![0u8; w * h];
            local_normalise(&img, &mut out, w, h, 8, &mut ns);
            out
        };
        let plain = norm(&|_| 1.0);
        let gained = norm(&|_| 1.6);
        // a ramp from 0.6 to 1.8 across the view (a light from the side)
        let ramp = norm(&|i| 0.6 + 1.2 * (i % w) as f32 / (w - 1) as f32);
        let inner = |x: usize, y: usize| (12..w - 12).contains(&x) && (12..h - 12).contains(&y);
        let (mut d_gain, mut d_ramp, mut d_raw) = (0u32, 0u32, 0f32);
        for y in 0..h {
            for x in 0..w {
                if inner(x, y) {
                    let i = y * w + x;
                    d_gain = d_gain.max(plain[i].abs_diff(gained[i]) as u32);
                    d_ramp = d_ramp.max(plain[i].abs_diff(ramp[i]) as u32);
                    let shaded = tex[i] * (0.6 + 1.2 * x as f32 / (w - 1) as f32);
                    d_raw = d_raw.max((shaded - tex[i]).abs());
                }
            }
        }
        assert!(d_gain <= 1, "a gain moves normalised values by {d_gain}");
        // unnormalised, the ramp moves intensities by up to ~90 DN
        assert!(d_raw > 60.0, "{d_raw}");
        assert!(
            d_ramp <= 4,
            "a shading ramp moves normalised values by {d_ramp}"
        );
    }

    #[test]
    fn normalised_sampling_keeps_the_plain_views() {
        let (w, h) = (64, 32);
        let img: Vec<u8> = (0..w * h).map(|i| (30 + (i * 37) % 200) as u8).collect();
        let img2: Vec<u8> = img.iter().chain(img.iter()).copied().collect();
        let mut scratch = PyramidScratch::default();
        let smoothed = Sampling {
            level: 1,
            smoothing: 2,
            local_norm: 0,
        };
        let mut plain = Views::default();
        plain.downsample_from(&img2, w, h, 2, smoothed, &mut scratch);
        assert!(plain.plain.is_empty());
        assert_eq!(plain.plane(1, Plane::Plain), plain.view(1));
        let mut v = Views::default();
        let normalised = Sampling {
            local_norm: 4,
            ..smoothed
        };
        v.downsample_from(&img2, w, h, 2, normalised, &mut scratch);
        // the plain plane is the smoothed level; the features are it normalised, view by view
        assert_eq!(v.plain, plain.data);
        let expect = local_normalise_reference(plain.view(0), 32, 16, 4);
        for c in 0..2 {
            assert_eq!(v.plane(c, Plane::Plain), plain.view(c));
            let d = v
                .view(c)
                .iter()
                .zip(&expect)
                .map(|(a, b)| a.abs_diff(*b))
                .max();
            assert!(d <= Some(2), "view {c}: {d:?}");
        }
        // and back: a sampling without normalisation empties the plain plane
        v.downsample_from(&img2, w, h, 2, smoothed, &mut scratch);
        assert!(v.plain.is_empty());
        assert_eq!(v.data, plain.data);
    }

    #[test]
    fn pyramid_and_sampling() {
        let (w, h) = (8, 4);
        let img: Vec<u8> = (0..w * h).map(|i| ((i % w) * 10) as u8).collect();
        let mut v = Views::default();
        let mut scratch = PyramidScratch::default();
        v.downsample_from(&img, w, h, 1, Sampling::level(1), &mut scratch);
        assert_eq!((v.width, v.height), (4, 2));
        assert_eq!(v.data[0], 5); // (0 + 10 + 0 + 10) / 4
        v.downsample_from(&img, w, h, 1, Sampling::level(2), &mut scratch);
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
            v.downsample_from(&big, bw, bh, 1, Sampling::level(level), &mut scratch);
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
