"""Image features: part outlines and dots, contours, marks and holes, chessboard corners, the jump gate."""
