//! Recorded frames as a [`FrameSource`]: any file GStreamer can decode (the `record`
//! template's Matroska/FFV1 of stacked GRAY8 views, or a compressed video), through
//! `filesrc ! decodebin ! videoconvert ! GRAY8 ! appsink`.

use std::path::Path;

use ferncap_core::camera::CameraRig;
use ferncap_core::eval::FrameSource;
use gst::prelude::*;

/// How long to wait for one decoded frame before giving up.
const FRAME_TIMEOUT: gst::ClockTime = gst::ClockTime::from_seconds(60);

/// Frames decoded from a recording, in stream order.
pub struct DecodedFrames {
    pipeline: gst::Pipeline,
    sink: gst_app::AppSink,
    what: String,
    /// The stacked frame size the cameras need.
    width: u32,
    height: u32,
    views: usize,
    read: usize,
}

impl DecodedFrames {
    /// Starts decoding `path`, whose frames must be `cameras`' views stacked top to bottom.
    pub fn open(path: &Path, cameras: &CameraRig) -> Result<Self, Box<dyn std::error::Error>> {
        if !path.is_file() {
            return Err(format!("{}: no such recording", path.display()).into());
        }
        super::run::init_gst()?;
        let pipeline = gst::parse::launch(
            "filesrc name=src ! decodebin ! videoconvert ! video/x-raw,format=GRAY8 \
             ! appsink name=sink sync=false max-buffers=4",
        )?
        .downcast::<gst::Pipeline>()
        .map_err(|_| "the decoding pipeline is not a pipeline")?;
        let src = pipeline
            .by_name("src")
            .ok_or("the decoding pipeline has no filesrc")?;
        src.set_property("location", path.to_string_lossy().as_ref());
        let sink = pipeline
            .by_name("sink")
            .and_then(|s| s.downcast::<gst_app::AppSink>().ok())
            .ok_or("the decoding pipeline has no appsink")?;
        pipeline.set_state(gst::State::Playing)?;
        let (w, h) = cameras.view_size();
        Ok(DecodedFrames {
            pipeline,
            sink,
            what: format!("recording {}", path.display()),
            width: w,
            height: h * cameras.len() as u32,
            views: cameras.len(),
            read: 0,
        })
    }

    fn err(&self, msg: String) -> ferncap_core::Error {
        ferncap_core::Error::invalid(self.what.clone(), msg)
    }

    /// The bus error that stopped decoding, if any.
    fn bus_error(&self) -> Option<String> {
        let bus = self.pipeline.bus()?;
        while let Some(msg) = bus.pop_filtered(&[gst::MessageType::Error]) {
            if let gst::MessageView::Error(e) = msg.view() {
                return Some(format!(
                    "{}{}",
                    e.error(),
                    e.debug().map(|d| format!(" ({d})")).unwrap_or_default()
                ));
            }
        }
        None
    }

    /// The next decoded frame, `Ok(None)` at the end of the stream.
    fn next(&mut self) -> ferncap_core::Result<Option<gst::Sample>> {
        match self.sink.try_pull_sample(FRAME_TIMEOUT) {
            Some(s) => Ok(Some(s)),
            None => match self.bus_error() {
                Some(e) => Err(self.err(format!("cannot decode: {e}"))),
                None if self.sink.is_eos() => Ok(None),
                None => Err(self.err(format!(
                    "no frame decoded within {} s",
                    FRAME_TIMEOUT.seconds()
                ))),
            },
        }
    }
}

impl Drop for DecodedFrames {
    fn drop(&mut self) {
        let _ = self.pipeline.set_state(gst::State::Null);
    }
}

impl FrameSource for DecodedFrames {
    fn frame_count(&self) -> Option<usize> {
        None
    }

    fn fill(&mut self, start: usize, frame_len: usize, out: &mut [u8]) -> ferncap_core::Result<()> {
        let (w, h) = (self.width as usize, self.height as usize);
        if frame_len != w * h || start != self.read {
            return Err(self.err(format!(
                "frames {start}… of {frame_len} bytes asked; the stream is at frame {} of \
                 {w}×{h}",
                self.read
            )));
        }
        for frame in out.chunks_mut(frame_len) {
            let Some(sample) = self.next()? else {
                return Err(self.err(format!(
                    "ends after {} frames, but the truth has more states",
                    self.read
                )));
            };
            let caps = sample
                .caps()
                .ok_or_else(|| self.err("a decoded frame has no caps".into()))?;
            let info = gst_video::VideoInfo::from_caps(caps)
                .map_err(|e| self.err(format!("decoded caps {caps}: {e}")))?;
            if (info.width(), info.height()) != (self.width, self.height) {
                return Err(self.err(format!(
                    "frames are {}×{}; the {} cameras need {w}×{h} (views of {w}×{} stacked \
                     top to bottom)",
                    info.width(),
                    info.height(),
                    self.views,
                    h / self.views.max(1)
                )));
            }
            let buffer = sample
                .buffer()
                .ok_or_else(|| self.err("a decoded frame has no buffer".into()))?;
            let map = buffer
                .map_readable()
                .map_err(|_| self.err("cannot read a decoded frame".into()))?;
            let stride = info.stride()[0] as usize;
            let offset = info.offset()[0];
            if map.len() < offset + stride * (h - 1) + w {
                return Err(self.err(format!(
                    "frame {} has {} bytes, too few for {w}×{h} at stride {stride}",
                    self.read,
                    map.len()
                )));
            }
            for (y, row) in frame.chunks_mut(w).enumerate() {
                let a = offset + y * stride;
                row.copy_from_slice(&map[a..a + w]);
            }
            self.read += 1;
        }
        Ok(())
    }

    fn finish(&mut self, read: usize) -> ferncap_core::Result<()> {
        match self.next()? {
            Some(_) => Err(self.err(format!("has more frames than the truth's {read} states"))),
            None => Ok(()),
        }
    }
}
