# Outcome of the marker detector (vs_perception detector_node) for one image, published on ~/status
# after every image (reliable, transient local, keep last 10: a late joiner sees the latest) and when
# its waiting state changes. Features are published only with code OK; every other code means no
# features for that image (a controller's stale-input watchdog then stops the arm).

# Codes: 0 features published; 1-9 the image was read but gave no features; 10-19 waiting for input;
# 20-29 bad input.
# The marker was found with all four corners: features published.
uint8 OK = 0
# No marker of the dictionary in the image.
uint8 NO_MARKER = 1
# Markers of the dictionary, none with the target's id (marker_ids lists what was seen).
uint8 WRONG_ID = 2
# The target marker is cut by (or touches) the image border, or was lost there: its corners are not
# all trustworthy.
uint8 PARTIAL_VIEW = 3
# The target's id is seen more than once.
uint8 AMBIGUOUS = 4
# No camera_info yet: images are not processed until the intrinsics are known.
uint8 WAITING_FOR_CAMERA_INFO = 10
# camera_info received: ready, waiting for images (published once when the intrinsics arrive or change).
uint8 WAITING_FOR_IMAGES = 11
# Image rejected: unsupported encoding, inconsistent size, step or data length, or a size different
# from camera_info's.
uint8 BAD_IMAGE = 20
# Image stamped before the first measurement of the current episode (EpisodeInfo): a late frame of an
# earlier episode, dropped.
uint8 STALE_IMAGE = 21
# The latest camera_info cannot be used (a distortion model other than plumb_bob, rational_polynomial or
# equidistant, a coefficient count that is not the model's, a K with fx or fy <= 0 or not finite):
# images are not processed, rather than published as if undistorted, until a usable one arrives.
uint8 BAD_CAMERA_INFO = 22

# frame_id, stamp: those of the image this status answers (the node's clock time for waiting states).
std_msgs/Header header

# One of the constants above.
uint8 code
# Episode and measurement index given to the image (the FeaturePoints.episode, .iteration it got or
# would have got).
uint32 episode
uint32 iteration
# Ids of every marker of the dictionary seen in the image, ascending [-].
int32[] marker_ids
# Wall-clock time spent on this image: conversion, detection, refinement, depth [ms].
float64 processing_ms
# Human-readable detail, empty when code is OK.
string message
