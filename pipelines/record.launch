# Record synchronised stacked frames losslessly (FFV1 in Matroska, with timestamps) while
# tracking live. Defaults record the synthetic rig; for cameras, replace the source.
rigrender rig={rig=default} cameras={cameras=helmet-wide} performance={performance=seed=1}
    frames={frames=600} is-live={live=true}
  ! tee name=t
t. ! queue ! avenc_ffv1 ! matroskamux ! filesink location={out=take.mkv}
t. ! queue ! fernregress model={model}
  ! facefilter sigma-t={sigma_t=3.5} sigma-v={sigma_v=0.05} ! filesink location={take=live.jsonl}
