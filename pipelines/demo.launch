# The live demo: a synthetic stereo helmet (rigrender, live) performing, tracked, filtered and
# streamed over OSC (VMC). A monitor branch lets `ferncap demo` measure fps, latency and
# accuracy against the rendered truth; it drops its oldest state when nobody reads it and does
# not wait at EOS for its states to be read (`ferncap run demo`), so it never holds the OSC
# branch or the end of the stream up.
rigrender rig={rig=default} cameras={cameras=helmet-wide} performance={performance=seed=1}
    frames={frames=1200} is-live=true
  ! fernregress model={model}
  ! facefilter sigma-t={sigma_t=3.5} sigma-v={sigma_v=0.05}
  ! tee name=t
t. ! queue ! oscsink host={host=127.0.0.1} port={port=39539} protocol={protocol=vmc}
t. ! queue ! appsink name=monitor sync=false emit-signals=false max-buffers=64 drop=true
    wait-on-eos=false
