from elbow_common.testing import isolate_dds

isolate_dds()
