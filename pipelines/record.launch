# Record synchronised stacked frames losslessly (raw GRAY8 in Matroska, with timestamps) while
# tracking live. Raw frames cost no CPU to write (FFV1 costs about two cores at 60 fps for
# 1280×1440) and retrack at tracking speed; they take 1.8 MB a frame (110 MB/s at 60 fps).
# The take file gets every state: fernregress blocks instead of dropping (leaky=block) behind
# a deep state queue, so a slow disk delays states but never loses one; a write error (a full
# disk) stops the pipeline with an error naming the file. The take keeps each frame's camera
# timecode (its GstVideoTimeCodeMeta, else the clock's): retrack with timecodes=<the take> to
# keep it (Matroska stores no timecode meta). Defaults record the synthetic rig; for cameras,
# replace the source.
rigrender rig={rig=default} cameras={cameras=helmet-wide} performance={performance=seed=1}
    frames={frames=600} is-live={live=true}
  ! tee name=t
t. ! queue max-size-buffers=120 max-size-bytes=0 max-size-time=0
  ! matroskamux ! filesink location={out=take.mkv}
t. ! queue max-size-buffers=8 max-size-bytes=0 max-size-time=0
  ! fernregress model={model} leaky=block cameras={tracking_cameras=}
  ! queue max-size-buffers=0 max-size-bytes=67108864 max-size-time=0
  ! facefilter sigma-t={sigma_t=3.5} sigma-v={sigma_v=0.05} ! filesink location={take=live.jsonl}
