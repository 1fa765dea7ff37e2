"""The live view: a page on loopback that shows every device's estimate, status and sensors."""
