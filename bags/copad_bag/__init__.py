"""copad-bag: DAIR-V2X-Seq scenes to rosbag2 (mcap/sqlite3), replay onto topics with /clock, record."""
