"""Scale-out: jobs of independent tasks, in this process or on Dask.

* :mod:`.engine`  the engine choice: in-process, a LocalCluster of N workers, or a scheduler
* :mod:`.cache`   finished tasks on disk under a hash of the job and the code (resumable jobs)
* :mod:`.bricks`  the tasks of an out-of-core mesh (seed lines, bricks) and their stitching
* :mod:`.meshjob` the bricked mesh job (a MeshResult like the single-process pipeline's)
* :mod:`.frames`  animations: smooth camera and c paths, one task per frame, MP4 / GIF / PNG folder
* :mod:`.tiles`   big renders: tiles as tasks, streamed into one PNG
"""
