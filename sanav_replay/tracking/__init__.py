"""Steps 6-7: detect the robot (our own Viola-Jones cascade through cv2.CascadeClassifier),
track it (KLT) and filter it (Kalman).

Modules: ``haar`` (integral images, Haar features), ``boost`` (Gentle AdaBoost stumps, the
attentional cascade, hard-negative mining), ``cascade_xml`` (OpenCV cascade XML),
``training_data`` (samples from simulator renders or image folders, the training recipe),
``detector`` (RobotDetector), ``klt``, ``kalman`` and ``tracker`` (RobotTracker, TrackStep).
"""
