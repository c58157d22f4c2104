# Retrack a recorded take as fast as the CPU allows, writing the states as JSON lines.
filesrc location={in=take.mkv} ! matroskademux ! avdec_ffv1 ! videoconvert
  ! video/x-raw,format=GRAY8
  ! fernregress model={model}
  ! facefilter sigma-t={sigma_t=3.5} sigma-v={sigma_v=0.05}
  ! filesink location={out=take.jsonl} sync=false
