<?xml version="1.0" encoding="UTF-8"?>
<!-- Zebra crossings on every arm: pedestrians have priority over vehicles on them. -->
<connections>
    <crossing node="C" edges="WC CW" priority="true" width="4.0"/>
    <crossing node="C" edges="EC CE" priority="true" width="4.0"/>
    <crossing node="C" edges="NC CN" priority="true" width="4.0"/>
    <crossing node="C" edges="SC CS" priority="true" width="4.0"/>
</connections>
