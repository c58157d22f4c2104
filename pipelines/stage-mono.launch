# Stage capture with one V4L2 camera: undistorted, tracked, filtered, streamed over OSC.
v4l2src device={camera=/dev/video0} do-timestamp=true
  ! videoconvert ! videoscale ! video/x-raw,format=GRAY8,width={width=1280},height={height=720}
  ! queue max-size-buffers=2 leaky=downstream
  ! multicamsync timeout={timeout_ns=25000000}
  ! undistort calibration={calibration}
  ! fernregress model={model} undistorted=true cameras={tracking_cameras=}
  ! facefilter sigma-t={sigma_t=3.5} sigma-v={sigma_v=0.05}
  ! oscsink host={host=127.0.0.1} port={port=39539} protocol={protocol=vmc}
