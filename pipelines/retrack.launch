# Retrack a recorded take as fast as the CPU allows, writing the states as JSON lines. Raw
# recordings (the record template's) need no decoding; FFV1 and other lossless recordings are
# decoded by decodebin.
filesrc location={in=take.mkv} ! matroskademux ! decodebin ! videoconvert
  ! video/x-raw,format=GRAY8
  ! fernregress model={model}
  ! facefilter sigma-t={sigma_t=3.5} sigma-v={sigma_v=0.05}
  ! filesink location={out=take.jsonl} sync=false
