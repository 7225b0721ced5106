# Any viewpoint around the table, in spherical coordinates about `target`:
#   python -m vil.collect viewpoint=parametric viewpoint.azimuth=30 viewpoint.elevation=60 viewpoint.name=az30_el60
# and the ad-hoc evaluation view of vil.eval (its `name` is then replaced by the pose's label):
#   python -m vil.eval run_dir=<run> viewpoints=[parametric] viewpoint.azimuth=-50 viewpoint.elevation=40 viewpoint.distance=1.1
# azimuth 0 looks from the front (-y); positive azimuth moves the camera towards +x; elevation 90 = top.
name: parametric
target: [0.0, 0.6, 0.0]
azimuth: -18.43
elevation: 43.49
distance: 0.8718
fovy: 78
roll: 0
motion: null
