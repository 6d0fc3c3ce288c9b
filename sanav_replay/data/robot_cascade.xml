<?xml version="1.0"?>
<opencv_storage>
<cascade>
  <stageType>BOOST</stageType>
  <featureType>HAAR</featureType>
  <height>24</height>
  <width>24</width>
  <stageParams>
    <boostType>GAB</boostType>
    <minHitRate>0.998</minHitRate>
    <maxFalseAlarm>0.5</maxFalseAlarm>
    <weightTrimRate>1.</weightTrimRate>
    <maxDepth>1</maxDepth>
    <maxWeakCount>60</maxWeakCount></stageParams>
  <featureParams>
    <maxCatCount>0</maxCatCount>
    <featSize>1</featSize>
    <mode>ALL</mode></featureParams>
  <sanav_marker_fraction>0.8</sanav_marker_fraction>
  <sanav_seed>20240605.0</sanav_seed>
  <stageNum>5</stageNum>
  <stages>
    <!-- stage 0 -->
    <_>
      <maxWeakCount>1</maxWeakCount>
      <stageThreshold>0.9588437080383301</stageThreshold>
      <weakClassifiers>
        <_>
          <internalNodes>
            0 -1 0 -0.011699816212058067</internalNodes>
          <leafValues>
            0.9588437080383301 -0.9989790916442871</leafValues></_>
      </weakClassifiers></_>
    <!-- stage 1 -->
    <_>
      <maxWeakCount>2</maxWeakCount>
      <stageThreshold>-0.10962098836898804</stageThreshold>
      <weakClassifiers>
        <_>
          <internalNodes>
            0 -1 1 -0.01474679447710514</internalNodes>
          <leafValues>
            0.9491192698478699 -0.991815984249115</leafValues></_>
        <_>
          <internalNodes>
            0 -1 2 -0.021171152591705322</internalNodes>
          <leafValues>
            0.882194995880127 -0.9702534675598145</leafValues></_>
      </weakClassifiers></_>
    <!-- stage 2 -->
    <_>
      <maxWeakCount>2</maxWeakCount>
      <stageThreshold>0.054849326610565186</stageThreshold>
      <weakClassifiers>
        <_>
          <internalNodes>
            0 -1 3 0.039825424551963806</internalNodes>
          <leafValues>
            -0.8504852056503296 0.9162161350250244</leafValues></_>
        <_>
          <internalNodes>
            0 -1 4 -0.0589071549475193</internalNodes>
          <leafValues>
            0.9053345322608948 -0.8446732759475708</leafValues></_>
      </weakClassifiers></_>
    <!-- stage 3 -->
    <_>
      <maxWeakCount>2</maxWeakCount>
      <stageThreshold>0.041061222553253174</stageThreshold>
      <weakClassifiers>
        <_>
          <internalNodes>
            0 -1 5 -0.02473205327987671</internalNodes>
          <leafValues>
            0.9312580227851868 -0.9237144589424133</leafValues></_>
        <_>
          <internalNodes>
            0 -1 6 0.05811119079589844</internalNodes>
          <leafValues>
            -0.8293761014938354 0.9647756814956665</leafValues></_>
      </weakClassifiers></_>
    <!-- stage 4 -->
    <_>
      <maxWeakCount>3</maxWeakCount>
      <stageThreshold>-0.8939763903617859</stageThreshold>
      <weakClassifiers>
        <_>
          <internalNodes>
            0 -1 7 0.02201700210571289</internalNodes>
          <leafValues>
            -0.8928124904632568 0.9263529777526855</leafValues></_>
        <_>
          <internalNodes>
            0 -1 8 0.011625217273831367</internalNodes>
          <leafValues>
            -0.8370602130889893 0.9790024161338806</leafValues></_>
        <_>
          <internalNodes>
            0 -1 9 0.007330224383622408</internalNodes>
          <leafValues>
            -0.9006223082542419 0.8358963131904602</leafValues></_>
      </weakClassifiers></_>
  </stages>
  <features>
    <_>
      <rects>
        <_>
          11 9 2 6 -1.0</_>
        <_>
          11 11 2 2 3.0</_>
      </rects>
      <tilted>0</tilted></_>
    <_>
      <rects>
        <_>
          9 7 6 8 -1.0</_>
        <_>
          11 7 2 8 3.0</_>
      </rects>
      <tilted>0</tilted></_>
    <_>
      <rects>
        <_>
          17 1 6 12 -1.0</_>
        <_>
          17 1 6 6 2.0</_>
      </rects>
      <tilted>0</tilted></_>
    <_>
      <rects>
        <_>
          6 18 15 6 -1.0</_>
        <_>
          6 18 15 3 2.0</_>
      </rects>
      <tilted>0</tilted></_>
    <_>
      <rects>
        <_>
          4 0 17 6 -1.0</_>
        <_>
          4 0 17 3 2.0</_>
      </rects>
      <tilted>0</tilted></_>
    <_>
      <rects>
        <_>
          0 4 6 14 -1.0</_>
        <_>
          0 4 3 14 2.0</_>
      </rects>
      <tilted>0</tilted></_>
    <_>
      <rects>
        <_>
          18 2 6 17 -1.0</_>
        <_>
          18 2 3 17 2.0</_>
      </rects>
      <tilted>0</tilted></_>
    <_>
      <rects>
        <_>
          19 4 3 18 -1.0</_>
        <_>
          19 10 3 6 3.0</_>
      </rects>
      <tilted>0</tilted></_>
    <_>
      <rects>
        <_>
          0 0 16 4 -1.0</_>
        <_>
          0 0 8 2 2.0</_>
        <_>
          8 2 8 2 2.0</_>
      </rects>
      <tilted>0</tilted></_>
    <_>
      <rects>
        <_>
          0 10 5 10 -1.0</_>
        <_>
          0 10 5 5 2.0</_>
      </rects>
      <tilted>0</tilted></_>
  </features></cascade>
</opencv_storage>
