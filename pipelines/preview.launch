# The director's preview on a monitor: the synthetic stereo helmet (replace rigrender by the
# stage's cameras and multicamsync), tracked and filtered, with the tracked rig drawn over
# each view, a digital-double inset and a HUD. The states also go out over OSC.
rigrender rig={rig=default} cameras={cameras=helmet-wide} performance={performance=seed=1}
    frames={frames=1200} is-live=true
  ! tee name=t
t. ! queue ! fernregress model={model} timecode-start={tc_start=00:00:00:00}
  ! facefilter sigma-t={sigma_t=3.5} sigma-v={sigma_v=0.05} ! tee name=s
s. ! queue ! oscsink host={host=127.0.0.1} port={port=39539} protocol={protocol=vmc}
s. ! queue ! ov.state
t. ! queue ! ov.video
faceoverlay name=ov rig={rig=default} model={model} draw={draw=landmarks} inset-size={inset=240}
    inset-yaw={inset_yaw=90}
  ! videoconvert ! autovideosink sync=false
