# Stage capture with a stereo helmet: two V4L2 cameras, synchronised, undistorted, tracked,
# filtered and streamed over OSC. The model must be trained for this camera rig
# (`ferncap train --cameras {calibration}`); frames are undistorted, so fernregress samples
# them through the pinhole models. After a knock, tracking_cameras=refined.json (and
# calibration=refined.json) tracks with the rig `ferncap align --refine-cameras` wrote.
multicamsync name=sync timeout={timeout_ns=25000000}
  ! undistort calibration={calibration}
  ! fernregress model={model} undistorted=true cameras={tracking_cameras=}
  ! facefilter sigma-t={sigma_t=3.5} sigma-v={sigma_v=0.05}
  ! oscsink host={host=127.0.0.1} port={port=39539} protocol={protocol=vmc}
v4l2src device={left=/dev/video0} do-timestamp=true
  ! videoconvert ! videoscale ! video/x-raw,format=GRAY8,width={width=1280},height={height=720}
  ! queue max-size-buffers=2 leaky=downstream ! sync.sink_0
v4l2src device={right=/dev/video2} do-timestamp=true
  ! videoconvert ! videoscale ! video/x-raw,format=GRAY8,width={width=1280},height={height=720}
  ! queue max-size-buffers=2 leaky=downstream ! sync.sink_1
