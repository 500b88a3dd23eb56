# The shared results volume of the study and merge jobs: every pod of the Indexed Job writes its
# own shard folder in it, the merge job reads them all (ReadWriteMany: NFS, CephFS, EFS, …).
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: pouch-results
spec:
  accessModes:
    - ReadWriteMany
  resources:
    requests:
      storage: 10Gi
