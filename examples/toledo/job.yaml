# Toledo: OpenDroneMap's old test block (47 DJI FC350 frames over Toledo, Ohio; /work/shared/data/toledo-dji,
# see its SOURCE.md), from EXIF GPS priors and automatic tie points, with the five points of its gcp_list:
#
#   geoortho batch examples/toledo/job.yaml -o toledo-out      (GEOORTHO_TEST_DATA: the data folder)
#
# The gcp_list's points are NOT survey truth: they were reverse-geotagged from an ODM orthophoto (metre-level), their
# heights are placeholders (400 m for every point) and their image observations do not all mark one feature. So
# they are used horizontally only: two as horizontal control (no prior on their heights), three held out as
# horizontal-only check points (the ASPRS horizontal figures; no vertical ones). docs/batch.md has the figures.
images: ["${GEOORTHO_TEST_DATA}/toledo-dji/images/DJI_*.JPG"]
terrain:
  height_m: 2.4            # the ground plane in the drone's height datum (docs/frame.md); the adjustment refines it
control:
  gcp: ${GEOORTHO_TEST_DATA}/toledo-dji/source_gcp/gcp_list.txt
  pixel_scale: 0.5         # the points were marked on the 2400 x 1800 originals; the images here are 1200 x 900
  gcp_sigma_m: [1.0, 1.0, null]   # metre-level positions, unknown heights: horizontal control
  # graded as check points: HV01, HV02 (unnamed in the file, so named by its coordinates) and HV03; HV04 and HV05,
  # seen in the most images, stay control
  hold_out: [HV01, 274915.887_4603307.715_400.000, HV03]
adjust:
  enabled: true            # EXIF GPS priors (5, 5, 10 m) and automatic tie points
accuracy:
  horizontal_only: true    # the check points' heights are placeholders
  # each mark is tested against the other marks of its point (never against the stated position): a mark more than
  # 10 m from its point's median is flagged, and the figures are given with every mark and without the flagged ones
  mark_tolerance_m: 10
mosaic:
  blend: multiband
