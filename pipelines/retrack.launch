# Retrack a recorded take as fast as the CPU allows, writing the states as JSON lines. Raw
# recordings (the record template's) need no decoding; FFV1 and other lossless recordings are
# decoded by decodebin. timecodes=live.jsonl (the take recorded beside the recording) gives
# every frame the timecode its live state had, the camera's own when the cameras sent one
# (Matroska keeps no timecode meta); without it, frames are labelled from the clock at the
# stream's rate from 00:00:00:00, as the live take was when the cameras sent none.
# tracking_cameras=refined.json tracks with a refined camera rig (`ferncap align
# --refine-cameras`) instead of the model's.
filesrc location={in=take.mkv} ! matroskademux ! decodebin ! videoconvert
  ! video/x-raw,format=GRAY8
  ! fernregress model={model} timecode-take={timecodes=} cameras={tracking_cameras=}
  ! facefilter sigma-t={sigma_t=3.5} sigma-v={sigma_v=0.05}
  ! filesink location={out=take.jsonl} sync=false
