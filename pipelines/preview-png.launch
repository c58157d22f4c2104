# One frame of the director's preview to a PNG (the README's screenshot): the built-in actor
# rendered at a fixed expression, tracked, and drawn over by faceoverlay.
rigrender rig={rig=default} cameras={cameras=helmet-wide}
    weights={weights=jawOpen=0.45,mouthSmile_L=0.6,mouthSmile_R=0.5,browInnerUp=0.5}
    num-buffers=1
  ! tee name=t
t. ! queue ! fernregress model={model} timecode-start={tc_start=10:00:00:00} ! ov.state
t. ! queue ! ov.video
faceoverlay name=ov rig={rig=default} model={model} draw={draw=mesh} inset-size={inset=240}
    inset-yaw={inset_yaw=90}
  ! videoconvert ! pngenc ! filesink location={out=preview.png}
