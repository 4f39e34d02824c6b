<?xml version="1.0" encoding="UTF-8"?>
<!-- The zebra crossing: pedestrians have priority over vehicles on it. -->
<connections>
    <crossing node="C" edges="WC CW" priority="true" width="4.0"/>
</connections>
