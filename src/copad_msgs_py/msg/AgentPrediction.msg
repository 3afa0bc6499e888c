# The multi-modal forecast of one agent.
uint64 track_id               # id of the fused track that was predicted (TrackArray source FUSED)
uint8 type                    # Track.TYPE_*
uint8 sub_type                # Track.SUB_TYPE_*
PredictedMode[] modes         # K modes (6 for CoPAD), ordered by decreasing probability
